"""nCAR (Sarkar, Paul, Pal, ICRA 2018): nearest-neighbour clustering and routing, centralised.

Clustering, as nCAR does it. The cost of serving a set of tasks is the cycle of one cluster
`A` plus a single there-and-back trip for every other task: `cycle(A) + Σ_{t∉A} single(t)`.
From every seed task a cluster grows by restricted nearest-neighbour chaining: the next member
is the pool task nearest to the last one added (pickups near and deliveries near:
`d(p_a, p_b) + d(q_a, q_b)`) among those whose request still fits the capacity bound; the
chain stops when none fits. Each seed keeps the prefix of its chain with the lowest total cost
(the seed alone costs its single trip). The seed with the lowest total wins, its cluster is
fixed and routed (pickups by nearest neighbour from the seed's pickup, then the deliveries by
nearest neighbour, then back: the cycle), its tasks leave the pool, and it repeats until the
pool is empty. A seed's chain depends on the pool only through the members it picked, so it is
recomputed only when one of them leaves the pool.

nCAR knows no robot types and no time windows. The policy chosen for a heterogeneous fleet:
- clusters are formed per cargo type, with the capacity bound of the smallest robot that
  carries that cargo, so that any robot that may carry a cluster can take it whole (nCAR's
  robots are interchangeable; this keeps them interchangeable within a cargo class). Larger
  robots therefore carry general clusters below their capacity. When capacities are ignored
  (`params.capacity` false) the robots' nominal capacities still bound the clusters: nCAR
  needs a bound, and without one a cargo class would become a single cluster;
- trips: in each trip round every robot takes at most one cluster. Clusters are dispatched
  cargo class by class, the class with the fewest carriers first (special cargo before
  general, so that the large robots are not all taken by general clusters), within a class in
  the order nCAR fixed them; each goes to the eligible robot not yet used in this round that
  reaches its first pickup earliest (free time + distance / speed, ties to the lower id) and
  is served from where and when that robot's previous trip ended;
- time windows are checked only after routing: the first late delivery's task is taken out of
  the trip (the rest is re-timed) until the trip is on time. Tasks taken out, and clusters no
  robot was free for, return to the pool and are clustered again in the next trip round; a
  task no eligible robot could still serve on its own is reported unassigned with a reason.
  Rounds continue until one assigns nothing (or `max_trips`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import Allocation
from . import AllocConfig
from .baseline_common import (Point, build_allocation, busy_reasons, effective, eligible,
                              feasible_from_start, real_tasks, serve_alone)


# --- the clustering ----------------------------------------------------------------------
class CycleCosts:
    """Distances between the pickups (`0..n-1`) and deliveries (`n..2n-1`) of one cargo class."""

    def __init__(self, tasks: list[Task], d: Estimator) -> None:
        n = self.n = len(tasks)
        pts = [t.pickup for t in tasks] + [t.delivery for t in tasks]
        self.m = np.array([[d(a, b) for b in pts] for a in pts], dtype=float).reshape(2 * n, 2 * n)
        self.single = np.array([self.m[i, n + i] + self.m[n + i, i] for i in range(n)])
        self.near = self.m[:n, :n] + self.m[n:, n:]

    def cycle(self, members: list[int]) -> tuple[float, list[tuple[int, str]]]:
        """The cluster's closed tour from the seed's pickup, and its visiting order."""
        n, m = self.n, self.m
        cur, length = members[0], 0.0
        order = [(members[0], "pickup")]
        left = list(members[1:])
        while left:  # pickups by nearest neighbour
            nxt = min(left, key=lambda j: m[cur, j])
            length += m[cur, nxt]
            cur = nxt
            left.remove(nxt)
            order.append((nxt, "pickup"))
        left = list(members)
        while left:  # then deliveries by nearest neighbour
            nxt = min(left, key=lambda j: m[cur, n + j])
            length += m[cur, n + nxt]
            cur = n + nxt
            left.remove(nxt)
            order.append((nxt, "delivery"))
        return length + m[cur, members[0]], order


@dataclass
class SeedChain:
    chain: list[int]  # the whole restricted nearest-neighbour chain
    best: list[int]  # its prefix of lowest total cost
    saving: float  # cycle(best) - Σ single(best): <= 0, the change of the total cost


def grow(seed: int, costs: CycleCosts, requests: np.ndarray, pool: np.ndarray,
         bound: float) -> SeedChain:
    chain, total = [seed], requests[seed]
    free = pool.copy()
    free[seed] = False
    best, best_saving = [seed], 0.0
    while True:
        ok = free & (requests <= bound - total + 1e-9)
        if not ok.any():
            break
        nxt = int(np.argmin(np.where(ok, costs.near[chain[-1]], np.inf)))
        chain.append(nxt)
        free[nxt] = False
        total += requests[nxt]
        saving = costs.cycle(chain)[0] - float(costs.single[chain].sum())
        if saving < best_saving - 1e-9:
            best, best_saving = list(chain), saving
    return SeedChain(chain, best, best_saving)


def clusters(tasks: list[Task], costs: CycleCosts, bound: float,
             subset: list[int]) -> list[list[Point]]:
    """nCAR on the tasks `subset` (indices into `tasks`): routed clusters in the order fixed."""
    requests = np.array([t.request for t in tasks], dtype=float)
    pool = np.zeros(len(tasks), dtype=bool)
    pool[subset] = True
    cache: dict[int, SeedChain] = {}
    out: list[list[Point]] = []
    while pool.any():
        for s in np.flatnonzero(pool):
            if int(s) not in cache:
                cache[int(s)] = grow(int(s), costs, requests, pool, bound)
        seed = min(cache, key=lambda s: (cache[s].saving, s))
        best = cache[seed].best
        if cache[seed].saving >= 0:  # no cluster saves anything: the rest go alone
            best = [seed]
        _, order = costs.cycle(best)
        out.append([(tasks[j], kind) for j, kind in order])
        pool[best] = False
        gone = set(best)
        cache = {s: c for s, c in cache.items() if pool[s] and not gone.intersection(c.chain)}
    return out


# --- dispatching to a heterogeneous fleet ------------------------------------------------
@dataclass
class Robot:
    agent: Agent  # as the constraints see it
    pos: Cell
    free_at: float = 0.0
    trips: int = 0
    order: list[Point] = field(default_factory=list)


def on_time(robot: Robot, points: list[Point],
            d: Estimator) -> tuple[list[Point], list[Task], float]:
    """Take the task of the first late delivery out of the trip until the trip is on time;
    returns the trip kept, the tasks taken out and when the robot is free again."""
    points, late = list(points), []
    while points:
        t, pos = robot.free_at, robot.pos
        bad = None
        for task, kind in points:
            target = task.pickup if kind == "pickup" else task.delivery
            t += d(pos, target, robot.agent.size) / robot.agent.speed
            pos = target
            if kind == "pickup":
                t = max(t, task.t_start)
            elif t > task.t_end + 1e-9 or not np.isfinite(t):
                bad = task
                break
        if bad is None:
            return points, late, t
        late.append(bad)
        points = [p for p in points if p[0].id != bad.id]
    return points, late, robot.free_at


def cluster_bound(instance: Instance, cargo: str) -> float:
    """The capacity of the smallest robot carrying `cargo` (nominal also without capacities)."""
    return min(a.capacity for a in instance.agents if a.carries(cargo))


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = config.estimator_name(instance)
    d = make_estimator(est_name, instance.grid, instance.layout)
    cap = instance.params.capacity
    tasks = real_tasks(instance)
    robots = [Robot(effective(a, cap), a.pos) for a in instance.agents]
    carried = [t for t in tasks if any(a.carries(t.cargo) for a in instance.agents)]
    classes = sorted({t.cargo for t in carried},
                     key=lambda c: (sum(a.carries(c) for a in instance.agents), c))
    members = {c: [t for t in carried if t.cargo == c] for c in classes}
    costs = {c: CycleCosts(members[c], d) for c in classes}
    bound = {c: cluster_bound(instance, c) for c in classes}
    pool = {t.id for t in carried}
    late_ids: set[int] = set()
    rounds = n_clusters = 0
    while pool and (config.max_trips is None or rounds < config.max_trips):
        # a task stays while some eligible robot could still serve it on its own
        pool = {t.id for t in carried if t.id in pool and any(
            eligible(r.agent, t) and serve_alone(r.agent, r.pos, r.free_at, t, d)
            for r in robots)}
        rounds += 1
        used: set[int] = set()
        assigned = 0
        for c in classes:
            subset = [i for i, t in enumerate(members[c]) if t.id in pool]
            if not subset:
                continue
            for trip in clusters(members[c], costs[c], bound[c], subset):
                n_clusters += 1
                request = sum(t.request for t, k in trip if k == "pickup")
                first = trip[0][0].pickup
                free = [r for r in robots if r.agent.id not in used
                        and r.agent.carries(c) and r.agent.capacity + 1e-9 >= request]
                if not free:
                    continue  # back to the pool for the next round
                robot = min(free, key=lambda r: (r.free_at + d(r.pos, first, r.agent.size)
                                                 / r.agent.speed, r.agent.id))
                kept, late, free_at = on_time(robot, trip, d)
                late_ids.update(t.id for t in late)
                if not kept:
                    continue
                used.add(robot.agent.id)
                robot.order += kept
                robot.trips += 1
                robot.pos, robot.free_at = kept[-1][0].delivery, free_at
                served = {t.id for t, _ in kept}
                pool -= served
                assigned += len(served)
        if not assigned:
            break

    orders = {r.agent.id: r.order for r in robots}
    assigned_ids = {t.id for o in orders.values() for t, _ in o}
    remaining = [t for t in tasks if t.id not in assigned_ids]
    why = busy_reasons(remaining, feasible_from_start(instance, remaining, d),
                       "time window lost: the eligible robots were busy with other clusters")
    why.update({t.root: "time window missed by nCAR's cluster routes (nCAR ignores windows)"
                for t in remaining if t.id in late_ids})
    return build_allocation(
        instance, "ncar", est_name, d, orders, remaining,
        {"runtime_s": time.perf_counter() - t0, "rounds": rounds, "messages": 0,
         "trips": max((r.trips for r in robots), default=0), "clusters": n_clusters,
         "cluster_bounds": bound, "dispatch_order": classes}, why)

