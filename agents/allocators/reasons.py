"""Why a task is left unassigned: every allocator names a reason, never drops one silently.

"Infeasible" is said only when it is true: no eligible agent, leaving its start at once, could
meet the window by exact grid distances for its footprint. Otherwise the reason says what
happened to it."""
from __future__ import annotations

from collections.abc import Callable

from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import AgentRoute

INFEASIBLE = "time window cannot be met by any eligible agent"
UNREACHABLE = "no eligible agent's footprint can reach its pickup and delivery"
ROUTES_FULL = "routes full: no eligible agent could fit it in its route on time"
NOT_WON = "not won: an eligible agent could serve it, but no auction gave it a place"
LATER_TRIPS = ("not won in a first trip, and every later trip began too late for its window")


def alone_on_time(agent: Agent, task: Task, d: Estimator) -> bool:
    """The agent, leaving its start at time 0, picks `task` up and delivers it in time."""
    v = agent.speed
    t_pick = max(task.t_start, d(agent.pos, task.pickup, agent.size) / v)
    return t_pick + d(task.pickup, task.delivery, agent.size) / v <= task.t_end + 1e-9


def unassigned_reasons(instance: Instance, remaining: list[Task], routes: list[AgentRoute],
                       capacity: bool = True, reach: Callable[[Agent, Task], bool] | None = None,
                       why: Callable[[Agent, Task], bool] | None = None,
                       exact: Estimator | None = None,
                       not_won: str = NOT_WON) -> list[tuple[int, str]]:
    """One entry per parent id with at least one piece left over. `why(agent, task)`, when
    given, says whether the task would still fit in that agent's final route on time;
    `not_won` is what is said of a task some agent could have served."""
    out: dict[int, str] = {}
    exact = exact or make_estimator("exact", instance.grid, instance.layout)
    for task in remaining:
        if task.root in out:
            continue
        carriers = [a for a in instance.agents if a.carries(task.cargo)]
        if not carriers:
            out[task.root] = f"no agent carries cargo {task.cargo!r}"
            continue
        if capacity:
            carriers = [a for a in carriers if a.capacity >= task.request]
            if not carriers:
                out[task.root] = "request exceeds the capacity of every eligible agent"
                continue
        if reach is not None:
            carriers = [a for a in carriers if reach(a, task)]
            if not carriers:
                out[task.root] = UNREACHABLE
                continue
        able = [a for a in carriers if alone_on_time(a, task, exact)]
        if not able:
            out[task.root] = INFEASIBLE
        elif why is not None and not any(why(a, task) for a in able):
            out[task.root] = ROUTES_FULL
        else:
            out[task.root] = not_won
    return sorted(out.items())
