"""CENTRAL (Ma, Li, Kumar, Koenig, AAMAS 2017, "Lifelong multi-agent path finding for online
pickup and delivery tasks"): a centre matches free agents to task pickups, round by round.

What runs here, in event time:
- a round happens at time `τ` when at least one agent is free (at `τ = 0` every agent is);
  the free agents are those whose last delivery ended by `τ`, standing at that delivery;
- the free agents are matched to the open tasks by the Hungarian method
  (`scipy.optimize.linear_sum_assignment`) on the travel distance from the agent to the task's
  pickup (estimator "exact" by default, the BFS grid distance). Every task is known from time 0
  (an offline instance: `t_start` is the earliest pickup, not a release time);
- infeasible pairs get a prohibitive cost larger than any sum of real costs, so the matching
  first serves as many feasible pairs as it can, then minimises the distance; matched pairs
  that turn out prohibitive are dropped. A pair is infeasible when the agent does not carry
  the cargo, the request exceeds its capacity (Eq. 2), or leaving at `τ` it cannot deliver by
  `t_end` (waiting for `t_start` is allowed);
- an agent carries one task at a time (pickup -> delivery) and is free again at the delivery;
  one task is one trip, so `max_trips` bounds the tasks per agent;
- the next round is at the earliest time an agent becomes free after `τ`; an agent left
  unmatched waits where it is for that round. Tasks no agent can still meet are dropped from
  the open set at the end and reported with a reason: the run ends when every agent is free
  and none could be matched.

CENTRAL is centralised: it sends no peer messages (`messages` is 0); `rounds` counts matchings.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import Allocation
from . import AllocConfig
from .baseline_common import (Point, build_allocation, busy_reasons, effective, eligible,
                              feasible_from_start, real_tasks, serve_alone)


@dataclass
class FreeAgent:
    agent: Agent  # as the constraints see it (`effective`)
    pos: Cell
    free_at: float
    trips: int = 0


def cost_matrix(free: list[FreeAgent], tasks: list[Task], tau: float,
                d: Estimator) -> tuple[np.ndarray, np.ndarray]:
    """Distances agent -> pickup and a mask of the feasible pairs, leaving at `tau`."""
    cost = np.zeros((len(free), len(tasks)))
    ok = np.zeros((len(free), len(tasks)), dtype=bool)
    for r, f in enumerate(free):
        for c, t in enumerate(tasks):
            if eligible(f.agent, t) and serve_alone(f.agent, f.pos, tau, t, d) is not None:
                ok[r, c] = True
                cost[r, c] = d(f.pos, t.pickup, f.agent.size)
    return cost, ok


def match(cost: np.ndarray, ok: np.ndarray) -> list[tuple[int, int]]:
    """Minimum-cost matching of rows to columns among the feasible pairs, serving as many
    feasible pairs as possible (Hungarian method on a cost with a prohibitive penalty)."""
    if cost.size == 0 or not ok.any():
        return []
    big = 1.0 + float(cost[ok].sum()) + 1.0
    rows, cols = linear_sum_assignment(np.where(ok, cost, big))
    return [(int(r), int(c)) for r, c in zip(rows, cols) if ok[r, c]]


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = config.estimator_name(instance)
    d = make_estimator(est_name, instance.grid, instance.layout)
    cap = instance.params.capacity
    tasks = real_tasks(instance)
    fleet = [FreeAgent(effective(a, cap), a.pos, 0.0) for a in instance.agents]
    orders: dict[int, list[Point]] = {a.id: [] for a in instance.agents}
    open_tasks = list(tasks)
    rounds = 0
    first_round: list[tuple[int, int]] = []
    tau = 0.0
    while open_tasks:
        active = [f for f in fleet if config.max_trips is None or f.trips < config.max_trips]
        free = [f for f in active if f.free_at <= tau]
        if free:
            rounds += 1
            cost, ok = cost_matrix(free, open_tasks, tau, d)
            pairs = match(cost, ok)
            if rounds == 1:
                first_round = [(free[r].agent.id, open_tasks[c].id) for r, c in pairs]
            for r, c in pairs:
                f, t = free[r], open_tasks[c]
                served = serve_alone(f.agent, f.pos, tau, t, d)
                orders[f.agent.id] += [(t, "pickup"), (t, "delivery")]
                f.pos, f.free_at, f.trips = t.delivery, served.t_drop, f.trips + 1
            done = {open_tasks[c].id for _, c in pairs}
            open_tasks = [t for t in open_tasks if t.id not in done]
        later = [f.free_at for f in active if f.free_at > tau]
        if not later:
            break  # every active agent is free and none was matched: nothing more fits
        tau = min(later)

    # the route is timed from the start at 0; an agent that waited idle for a round leaves
    # at once in that timing, which is never later, so every matched task stays feasible
    assigned = {t.id for o in orders.values() for t, _ in o}
    remaining = [t for t in tasks if t.id not in assigned]
    why = busy_reasons(remaining, feasible_from_start(instance, remaining, d),
                       "time window lost: the eligible agents were matched to other tasks")
    return build_allocation(
        instance, "central", est_name, d, orders, remaining,
        {"runtime_s": time.perf_counter() - t0, "rounds": rounds, "messages": 0,
         "trips": max((f.trips for f in fleet), default=0), "first_round": first_round},
        why)
