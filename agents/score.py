"""Eq. 9 task scores, bundle scores and the marginal-gain bid with best insertion (CBBA).

A bundle is served one item after another: go to its first pickup (waiting for `t_start`),
visit its points, go on to the next item. A task is its pickup then its delivery. Groups
(Alg. 3) are scored as the virtual task they stand for (`group_bid="virtual"`, the paper's
choice), as their member tasks served back to back (`"route"`), or as their members carried
together (`"carry"`: every pickup, then every delivery, in one fixed order that execution follows
too, so the bid is what the route earns).

Best insertion checks feasibility in O(1) per position with forward time slack (Savelsbergh
1992): a delay δ on arriving at an item is absorbed by its waits at pickups, and it is feasible
while δ stays within the slack of every later delivery. The gain of an insertion is the new
item's score plus the change of the items it delays, walked only until the delay is absorbed:
an item whose times do not change contributes exactly 0, so equal true values are equal floats.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator, Memo
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Task

from .options import GroupBid, values

GROUP_BIDS = values(GroupBid)
MEMO_PATHS = 32  # recent paths whose insertions a scorer keeps
Point = tuple[Task, str]  # (task, "pickup" | "delivery")


@dataclass(frozen=True)
class Stop:
    """Where and when an agent is free to begin its next task."""

    pos: Cell
    time: float


def eq9(task: Task, t_pick: float, t_drop: float, lam: float) -> float:
    """S = value · exp(-λ (T_pick - t_start)) · ln(λ (t_end - T_drop) + 1); None if late."""
    return task.value * math.exp(-lam * (t_pick - task.t_start)) * math.log(
        lam * (task.t_end - t_drop) + 1.0)


@dataclass(frozen=True)
class Visit:
    """One item served from a stop: its score, where it ends, and how it takes a delay: `wait`
    is the time it waits at pickups (a later arrival first eats into that), `slack` the
    largest delay on arrival at its first point that keeps all its deliveries on time."""

    score: float
    end: Stop
    wait: float
    slack: float


@dataclass(frozen=True)
class _Summary:
    """A path served from a start: per item the arrival time at its first point and its visit,
    and `fs[k]`, the largest arrival delay at item k the rest of the path can absorb."""

    arrive: tuple[float, ...]
    visits: tuple[Visit, ...]
    fs: tuple[float, ...]


def point_pos(point: Point) -> Cell:
    task, kind = point
    return task.pickup if kind == "pickup" else task.delivery


@dataclass
class TypeMemo:
    """What a scorer keeps that depends only on the agent's type (speed, footprint) and the
    scoring rule, never on where the agent is: scorers of one `Scorer.type_key` may share
    it, so that a fleet computes each item's shape and bound once per type."""

    shapes: dict = field(default_factory=dict)  # item id -> (item, its insertion.Shape)
    bounds: dict = field(default_factory=dict)  # item id -> (item, the most it can score)


@dataclass
class Scorer:
    """Scores tasks for one agent with one distance estimator. Distances are memoised; pass
    one `Memo` to every agent's scorer and the fleet shares it, and one `TypeMemo` to the
    scorers of one type."""

    agent: Agent
    distance: Estimator
    lam: float = 0.1
    group_bid: str = "virtual"
    # per recent (path, start): its summary and the insertions found on it; consensus often
    # takes an agent back to a path it had (it lost what it won after), so several are kept
    _memo: OrderedDict = field(default_factory=OrderedDict, repr=False)
    _points: dict = field(default_factory=dict, repr=False)
    typed: TypeMemo = field(default_factory=TypeMemo, repr=False)  # kept by agents.core

    def __post_init__(self) -> None:
        if self.group_bid not in GROUP_BIDS:
            raise ValueError(f"group_bid: unknown {self.group_bid!r}; choose one of "
                             f"{', '.join(GROUP_BIDS)}")
        if not isinstance(self.distance, Memo):
            self.distance = Memo(self.distance)

    @property
    def type_key(self) -> tuple:
        """Scorers with equal keys and one distance estimator may share one `TypeMemo`."""
        return (self.agent.speed, self.agent.size, self.lam, self.group_bid)

    def d(self, a: Cell, b: Cell) -> float:
        v = self.distance.cache.get((a, b, self.agent.size))
        return self.distance(a, b, self.agent.size) if v is None else v

    def points(self, item: Task) -> tuple[Point, ...]:
        """The points an item is served by, in order (a virtual group: its own two)."""
        got = self._points.get(item.id)
        if got is None or got[0] is not item:
            got = self._points[item.id] = (item, self._order(item))
        return got[1]

    def _order(self, item: Task) -> tuple[Point, ...]:
        if not item.members or self.group_bid == "virtual":
            return ((item, "pickup"), (item, "delivery"))
        if self.group_bid == "route":
            return tuple(p for m in item.members for p in ((m, "pickup"), (m, "delivery")))
        # carry: pickups by nearest neighbour from the earliest to open, deliveries by deadline
        left = sorted(item.members, key=lambda m: (m.t_start, m.id))
        order = [left.pop(0)]
        while left:
            here = order[-1].pickup
            nxt = min(left, key=lambda m: (self.d(here, m.pickup), m.t_start, m.id))
            left.remove(nxt)
            order.append(nxt)
        drops = sorted(item.members, key=lambda m: (m.t_end, m.id))
        return tuple([(m, "pickup") for m in order] + [(m, "delivery") for m in drops])

    def visit(self, item: Task, stop: Stop) -> Visit | None:
        """Serve `item` from `stop`; None when a delivery would be late or a point unreachable."""
        v, lam = self.agent.speed, self.lam
        if not item.members or self.group_bid == "virtual":  # the common case, unrolled
            t = stop.time + self.d(stop.pos, item.pickup) / v
            wait = item.t_start - t if t < item.t_start else 0.0
            t_pick = item.t_start if t < item.t_start else t  # exactly t_start when waiting
            t_drop = t_pick + self.d(item.pickup, item.delivery) / v
            if not t_drop <= item.t_end:
                return None
            return Visit(eq9(item, t_pick, t_drop, lam), Stop(item.delivery, t_drop), wait,
                         wait + item.t_end - t_drop)
        t, pos = stop.time, stop.pos
        score = wait = 0.0
        slack = math.inf
        picked: dict[int, float] = {}
        for task, kind in self.points(item):
            target = task.pickup if kind == "pickup" else task.delivery
            t += self.d(pos, target) / v
            pos = target
            if kind == "pickup":
                if t < task.t_start:
                    wait += task.t_start - t
                    t = task.t_start
                picked[task.id] = t
            else:
                if not t <= task.t_end:  # late, or never (inf)
                    return None
                slack = min(slack, wait + task.t_end - t)
                score += eq9(task, picked[task.id], t, lam)
        return Visit(score, Stop(pos, t), wait, slack)

    def serve(self, task: Task, stop: Stop) -> tuple[float, Stop] | None:
        """Score of serving `task` from `stop`, and where/when the agent is free afterwards."""
        got = self.visit(task, stop)
        return None if got is None else (got.score, got.end)

    def path_score(self, path: list[Task], start: Stop) -> float | None:
        """Σ Eq. 9 over the path in order; None when any task would be late."""
        total, stop = 0.0, start
        for task in path:
            got = self.visit(task, stop)
            if got is None:
                return None
            total += got.score
            stop = got.end
        return total

    def insertion(self, key: tuple, path: list[Task], start: Stop, task: Task,
                  base: float | None = None) -> tuple[float, int] | None:
        """`best_insertion`, memoised while the path (`key`: its ids) and the start stay the
        same: most rounds change only the others' bids, not this agent's path."""
        key = (key, start)
        memo = self._memo.get(key)
        if memo is None:
            memo = self._memo[key] = (self.summary(path, start), {})
            if len(self._memo) > MEMO_PATHS:
                self._memo.popitem(last=False)
        else:
            self._memo.move_to_end(key)
        summary, found_by = memo
        found = found_by.get(task.id, self)
        if found is self or (found is not None and found[2] is not task):
            best = self._best(path, start, task, summary)
            found = found_by[task.id] = None if best is None else (*best, task)
        return None if found is None else found[:2]

    def summary(self, path: list[Task], start: Stop) -> _Summary | None:
        arrive, visits, stop = [], [], start
        for item in path:
            first = point_pos(self.points(item)[0])
            arrive.append(stop.time + self.d(stop.pos, first) / self.agent.speed)
            got = self.visit(item, stop)
            if got is None:
                return None
            visits.append(got)
            stop = got.end
        fs = [math.inf] * (len(path) + 1)
        for k in range(len(path) - 1, -1, -1):
            fs[k] = min(visits[k].slack, visits[k].wait + fs[k + 1])
        return _Summary(tuple(arrive), tuple(visits), tuple(fs))

    def best_insertion(self, path: list[Task], start: Stop, task: Task,
                       base: float | None = None) -> tuple[float, int] | None:
        """The marginal gain `max_n S(path ⊕n task) - S(path)` and its position, keeping every
        task already on the path feasible; None when no position is feasible."""
        return self._best(path, start, task, self.summary(path, start))

    def _best(self, path: list[Task], start: Stop, task: Task,
              summary: _Summary | None) -> tuple[float, int] | None:
        if summary is None:
            return None
        v, lam = self.agent.speed, self.lam
        visits, arrive, fs = summary.visits, summary.arrive, summary.fs
        best: tuple[float, int] | None = None
        stop = start
        plain = not task.members or self.group_bid == "virtual"
        carry = self.d(task.pickup, task.delivery) / v if plain else 0.0
        for n in range(len(path) + 1):
            if n:
                stop = visits[n - 1].end
            if plain:
                # the agent is free at stop.time at the earliest, later at every later n:
                # once that is too late, or scores no more than the best, so is the rest
                t_pick = max(stop.time, task.t_start)
                if t_pick + carry > task.t_end:
                    break
                if best is not None and best[0] >= task.value * math.exp(
                        -lam * (t_pick - task.t_start)) * math.log(
                        lam * (task.t_end - t_pick - carry) + 1.0):
                    break
            own = self.visit(task, stop)
            if own is None:
                continue
            if n == len(path):
                gain = own.score
            else:
                first = point_pos(self.points(path[n])[0])
                delay = own.end.time + self.d(own.end.pos, first) / v - arrive[n]
                if delay > fs[n]:
                    continue
                if delay >= 0 and best is not None and own.score <= best[0]:
                    continue  # a delay only lowers the later scores: it cannot win
                gain = self._with_delay(path, n, own, visits)
                if gain is None:
                    continue
            if best is None or gain > best[0]:
                best = (gain, n)
        return best

    def _with_delay(self, path: list[Task], n: int, own: Visit,
                    visits: tuple[Visit, ...]) -> float | None:
        """The inserted item's score plus the change of every later item it moves, walked
        until one ends exactly when it did (from there on nothing changes)."""
        gain, stop = own.score, own.end
        for k in range(n, len(path)):
            got = self.visit(path[k], stop)
            if got is None:
                return None
            gain += got.score - visits[k].score
            if got.end == visits[k].end:
                break
            stop = got.end
        return gain
