"""Task processing: decomposition (Alg. 2), grouping (Alg. 3), unpacking and sorting (Alg. 5),
and the times along a route served in a fixed order."""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from gcbha.planner.distance import Estimator, distance_matrix
from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.model import Agent, Task

from .score import Stop


# --- Alg. 2 ---------------------------------------------------------------------------------
def decompose(tasks: list[Task], agents: list[Agent],
              piece_id: Callable[[Task, int], int] | None = None) -> list[Task]:
    """Split every task whose request exceeds the largest capacity into pieces of the smallest
    capacity, the last piece the remainder. Pieces keep `parent` and get fresh ids: after the
    largest id, or `piece_id(parent, k)` (k: the piece's index within its task) where every
    robot must derive the same ids alone."""
    if not agents:
        return list(tasks)
    big, small = max(a.capacity for a in agents), min(a.capacity for a in agents)
    next_id = max((t.id for t in tasks), default=-1) + 1
    out: list[Task] = []
    for task in tasks:
        if task.request <= big:
            out.append(task)
            continue
        remaining, k = task.request, 0
        while remaining > 0:
            piece = min(small, remaining)
            pid = next_id if piece_id is None else piece_id(task, k)
            out.append(replace(task, id=pid, request=piece, parent=task.root,
                               value=task.value * piece / task.request))
            next_id += 1
            k += 1
            remaining -= piece
    return out


# --- Alg. 3 ---------------------------------------------------------------------------------
@dataclass
class Grouping:
    """The virtual tasks the auction sees; each group's `members` are its real tasks."""

    groups: list[Task]


def _snap(grid: GridMap | None, cell: tuple[float, float]) -> Cell:
    """Round an averaged position to the nearest free cell (a planner needs a real cell)."""
    x, y = int(round(cell[0])), int(round(cell[1]))
    if grid is None or grid.is_free((x, y)):
        return (x, y)
    free = np.argwhere(~grid.blocked)  # (y, x) rows
    i = int(np.argmin((free[:, 1] - cell[0]) ** 2 + (free[:, 0] - cell[1]) ** 2))
    return (int(free[i, 1]), int(free[i, 0]))


def make_group(gid: int, members: list[Task], grid: GridMap | None) -> Task:
    """Summed request and value, earliest t_start and earliest t_end, averaged positions."""
    if len(members) == 1:
        return members[0]
    px = sum(t.pickup[0] for t in members) / len(members)
    py = sum(t.pickup[1] for t in members) / len(members)
    dx = sum(t.delivery[0] for t in members) / len(members)
    dy = sum(t.delivery[1] for t in members) / len(members)
    return Task(id=gid, pickup=_snap(grid, (px, py)), delivery=_snap(grid, (dx, dy)),
                t_start=min(t.t_start for t in members), t_end=min(t.t_end for t in members),
                request=sum(t.request for t in members), cargo=members[0].cargo,
                value=sum(t.value for t in members), members=tuple(members))


class _CycleCosts:
    """The two costs `nearestGroup` compares, on a precomputed distance matrix."""

    def __init__(self, tasks: list[Task], d: Estimator) -> None:
        pts = [t.pickup for t in tasks] + [t.delivery for t in tasks]
        n = len(tasks)
        self.n = n
        self.m = distance_matrix(d, pts, pts)
        self.single = np.array([2 * self.m[i, n + i] for i in range(n)])  # there and back
        # nearness of two tasks: pickups close and deliveries close
        self.near = self.m[:n, :n] + self.m[n:, n:] if n else np.zeros((0, 0))

    def all_tasks_cycle(self, members: list[int]) -> float:
        """A closed tour: pickups by nearest neighbour from the seed, then deliveries, then back."""
        n = self.n
        order = [members[0]]
        left = list(members[1:])
        cur, length = members[0], 0.0
        for block in (0, 1):
            if block:
                left = list(members)
            while left:
                nxt = min(left, key=lambda j: self.m[cur, j + block * n])
                length += self.m[cur, nxt + block * n]
                cur = nxt + block * n
                left.remove(nxt)
                order.append(nxt)
        return length + self.m[cur, members[0]]


def group(tasks: list[Task], request_group: float, d: Estimator,
          grid: GridMap | None = None,
          group_id: Callable[[list[Task]], int] | None = None) -> Grouping:
    """Alg. 3: take `nearestGroup` repeatedly until every task is in a group. Groups of two
    or more get fresh ids after the largest task id, or `group_id(members)`."""
    if not tasks:
        return Grouping([])
    costs = _CycleCosts(tasks, d)
    requests = np.array([t.request for t in tasks], dtype=float)
    cargo = np.array([t.cargo for t in tasks])
    remaining = np.ones(len(tasks), dtype=bool)
    next_id = max(t.id for t in tasks) + 1
    groups: list[Task] = []
    chains: dict[int, tuple[float, list[int], set[int]]] = {}
    while remaining.any():
        members = _nearest_group(costs, requests, cargo, remaining, request_group, chains)
        remaining[members] = False
        gone = set(members)
        for seed in [s for s, (_, _, used) in chains.items() if used & gone]:
            del chains[seed]  # its chain ran through a task now taken: build it again
        chosen = [tasks[i] for i in members]
        if len(members) == 1:
            gid = chosen[0].id
        elif group_id is not None:
            gid = group_id(chosen)
        else:
            gid, next_id = next_id, next_id + 1
        groups.append(make_group(gid, chosen, grid))
    return Grouping(groups)


def _nearest_group(costs: _CycleCosts, requests: np.ndarray, cargo: np.ndarray,
                   remaining: np.ndarray, r: float,
                   chains: dict[int, tuple[float, list[int], set[int]]]) -> list[int]:
    """`nearestGroup` as the paper writes it. Its cost `allTasksCycle(A) + singleTaskCycle(Â)`
    equals `Σ single + (cycle(A) - Σ_{t∈A} single(t))`, so only the saving is computed.

    A seed's chain only changes when a task it chose is taken (removing any other task
    leaves every nearest choice and every stopping test as it was), so `chains` keeps each
    seed's best prefix across calls and `group` drops the ones a new group runs through."""
    best_saving, best = 0.0, None
    candidates = np.flatnonzero(remaining)
    for seed in candidates:
        seed = int(seed)
        if seed not in chains:
            chains[seed] = _seed_chain(costs, requests, cargo, remaining, r, seed)
        saving, members, _ = chains[seed]
        if saving < best_saving - 1e-9:
            best_saving, best = saving, members
    return list(best) if best is not None else [int(candidates[0])]


def _seed_chain(costs: _CycleCosts, requests: np.ndarray, cargo: np.ndarray,
                remaining: np.ndarray, r: float, seed: int) -> tuple[float, list[int], set[int]]:
    """The best saving among the prefixes of `seed`'s nearest-neighbour chain, that prefix,
    and every task the chain chose (its validity)."""
    members = [seed]
    total = requests[seed]
    pool = remaining.copy()
    pool[seed] = False
    best_saving, best = 0.0, [seed]
    while total < r:
        ok = pool & (cargo == cargo[seed]) & (requests <= r - total)
        if not ok.any():
            break
        near = np.where(ok, costs.near[members[-1]], np.inf)
        nxt = int(np.argmin(near))
        members.append(nxt)
        pool[nxt] = False
        total += requests[nxt]
        saving = costs.all_tasks_cycle(members) - costs.single[members].sum()
        if saving < best_saving - 1e-9:
            best_saving, best = saving, list(members)
    return best_saving, best, set(members)


# --- Alg. 5 ---------------------------------------------------------------------------------
MAX_CARRY_GAP = 6  # bounds the insertion search to O(points²) on long bundles
@dataclass(frozen=True)
class RoutePoint:
    task: Task
    kind: str  # "pickup" | "delivery"
    pos: Cell
    eta: float


def route_times(points: list[tuple[Task, str]], agent: Agent, start: Cell, t0: float,
                d: Estimator) -> list[float] | None:
    """Arrival times along a route of pickups and deliveries, waiting for each `t_start`;
    None when a delivery would be late or the load would exceed the capacity."""
    t, pos, load, times = t0, start, 0.0, []
    for task, kind in points:
        target = task.pickup if kind == "pickup" else task.delivery
        t += d(pos, target, agent.size) / agent.speed
        if math.isinf(t):
            return None
        if kind == "pickup":
            t = max(t, task.t_start)
            load += task.request
            if load > agent.capacity + 1e-9:
                return None
        else:
            if t > task.t_end + 1e-9:
                return None
            load -= task.request
        pos = target
        times.append(t)
    return times


def route_score(points: list[tuple[Task, str]], times: list[float], t0: float,
                lam: float) -> float:
    """Eq. 10-11: every point reached at time T earns value · exp(-λ (T - t0))."""
    return sum(task.value * math.exp(-lam * (t - t0)) for (task, _), t in zip(points, times))


def unpack_and_sort(tasks: list[Task], agent: Agent, start: Cell, t0: float, d: Estimator,
                    lam: float, capacity: bool = True) -> tuple[list[RoutePoint], list[Task]]:
    """Alg. 5 by greedy best insertion of pickup and delivery points, each pickup before its
    delivery. Returns the route and the tasks that fit nowhere (to be auctioned again)."""
    if not capacity:
        agent = replace(agent, capacity=math.inf)
    memo: dict[tuple[Cell, Cell, int], float] = {}

    def dist(a: Cell, b: Cell, size: int = 1) -> float:
        v = memo.get((a, b, size))
        if v is None:
            v = memo[(a, b, size)] = float(d(a, b, size))
        return v

    route: list[tuple[Task, str]] = []
    pending = [t for task in tasks for t in task.real_tasks()]
    dropped: list[Task] = []
    while pending:
        best = None
        for task in pending:
            for i in range(len(route) + 1):
                # a delivery goes at most MAX_CARRY_GAP points after its pickup
                for j in range(i + 1, min(len(route) + 2, i + 2 + MAX_CARRY_GAP)):
                    cand = list(route)
                    cand.insert(i, (task, "pickup"))
                    cand.insert(j, (task, "delivery"))
                    times = route_times(cand, agent, start, t0, dist)
                    if times is None:
                        continue
                    s = route_score(cand, times, t0, lam)
                    if best is None or s > best[0]:
                        best = (s, task, cand)
        if best is None:
            dropped.extend(pending)
            break
        _, task, route = best
        pending.remove(task)
    times = route_times(route, agent, start, t0, dist) or []
    points = [RoutePoint(task, kind, task.pickup if kind == "pickup" else task.delivery, t)
              for (task, kind), t in zip(route, times)]
    return points, dropped


def timed(points: list[tuple[Task, str]], agent: Agent, start: Stop, d: Estimator
          ) -> list[RoutePoint]:
    """Estimated arrival times along a fixed order of points from `start`, waiting for each
    pickup's `t_start` (late deliveries keep their late times: the robot still serves them)."""
    t, pos, route = start.time, start.pos, []
    for task, kind in points:
        target = task.pickup if kind == "pickup" else task.delivery
        t += d(pos, target, agent.size) / agent.speed
        if kind == "pickup":
            t = max(t, task.t_start)
        route.append(RoutePoint(task, kind, target, t))
        pos = target
    return route
