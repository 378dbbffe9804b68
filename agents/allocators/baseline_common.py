"""Shared pieces of the centralised baselines (nCAR, CENTRAL, TA-priority, optimal, CBGA-Hunt).

They all plan on the same model as the auction (`auction.py`): real tasks (decomposed pieces
when capacities count), one continuous route per agent from its start at time 0 whose later
trips begin where and when the previous one ended, and ETAs from `route_times` so that the
reported Eq. 9 score is the one the route itself earns.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from gcbha.planner.distance import Estimator
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import AgentRoute, Allocation, finish_route, retime
from ..tasks import decompose
from .reasons import INFEASIBLE, unassigned_reasons

Point = tuple[Task, str]  # (task, "pickup" | "delivery")


def real_tasks(instance: Instance) -> list[Task]:
    """What is allocated: Alg. 2's pieces when capacities count, else the tasks as they are."""
    if instance.params.capacity:
        return decompose(instance.tasks, instance.agents)
    return list(instance.tasks)


def effective(agent: Agent, capacity: bool) -> Agent:
    """The agent as the constraints see it (unbounded capacity in "no capacity" mode)."""
    return agent if capacity else replace(agent, capacity=math.inf)


def eligible(agent: Agent, task: Task) -> bool:
    """Cargo type matches and the request fits in one trip (`agent` already `effective`)."""
    return agent.carries(task.cargo) and task.request <= agent.capacity + 1e-9


@dataclass(frozen=True)
class Served:
    """One task served on its own (pickup, then straight to its delivery)."""

    t_pick: float
    t_drop: float


def serve_alone(agent: Agent, pos: Cell, t: float, task: Task, d: Estimator) -> Served | None:
    """Times of serving `task` from (`pos`, `t`), waiting for `t_start`, with the same float
    operations as `route_times`; None if the delivery would be late or unreachable."""
    t_pick = t + d(pos, task.pickup, agent.size) / agent.speed
    t_pick = max(t_pick, task.t_start)
    t_drop = t_pick + d(task.pickup, task.delivery, agent.size) / agent.speed
    if math.isinf(t_drop) or t_drop > task.t_end + 1e-9:
        return None
    return Served(t_pick, t_drop)


def sequential(tasks: list[Task]) -> list[Point]:
    """Pickup then delivery of each task in turn: one task carried at a time."""
    return [(t, kind) for t in tasks for kind in ("pickup", "delivery")]


def build_allocation(instance: Instance, algorithm: str, estimator: str, d: Estimator,
                     orders: dict[int, list[Point]], remaining: list[Task], stats: dict,
                     why: dict[int, str] | None = None) -> Allocation:
    """Time every agent's visiting order from its start at 0 and assemble the result.

    `why` overrides the generic reasons of `unassigned_reasons` for parent ids where the
    allocator knows better (e.g. "eligible agents busy")."""
    cap = instance.params.capacity
    agents: list[AgentRoute] = []
    for a in instance.agents:
        order = orders.get(a.id, [])
        points = retime(a, order, d, cap) if order else []
        if points is None:  # an allocator bug, never a silent drop
            raise AssertionError(f"{algorithm}: agent {a.id}: its route became infeasible")
        agents.append(finish_route(a, points, instance, d))
    reasons = unassigned_reasons(instance, remaining, agents, cap)
    if why:
        reasons = [(j, why.get(j, r) if r != INFEASIBLE else r) for j, r in reasons]
    return Allocation(algorithm=algorithm, estimator=estimator, agents=agents,
                      unassigned=reasons, stats=stats)


def busy_reasons(remaining: list[Task], alone_ok: set[int], note: str) -> dict[int, str]:
    """Parents with a leftover piece that some eligible agent could serve alone from its start:
    the window was lost to the allocator's choices, not impossible."""
    return {t.root: note for t in remaining if t.id in alone_ok}


def feasible_from_start(instance: Instance, tasks: list[Task], d: Estimator) -> set[int]:
    """Ids of tasks some eligible agent could serve on its own, from its start at time 0."""
    cap = instance.params.capacity
    fleet = [effective(a, cap) for a in instance.agents]
    return {t.id for t in tasks
            if any(eligible(a, t) and serve_alone(a, a.pos, 0.0, t, d) for a in fleet)}
