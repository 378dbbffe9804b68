"""One GMAPD run: allocate, plan every agent's path through its route, execute the plan.

The planner gets, per agent, the cells of its route in order (lifelong: each target reached
starts the next leg); the simulator walks the moves and says what was delivered, what was
missed, and how long the paths actually were. `report()` gives the run as `gcbha.report/1`
(allocation, plan, execution, stats), the file `gcbha render` draws.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from gcbha.agents.allocation import Allocation, route_length
from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.planner.distance import make_estimator
from gcbha.scenarios.formats import instance_to_dict
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Instance, Task
from gcbha.scenarios.simulate import Execution, simulate

from . import planning

ESTIMATORS = ("eq8", "euclid", "manhattan", "exact")


@dataclass
class RunResult:
    instance: Instance
    allocation: Allocation
    alloc_wall_s: float
    plan: planning.Planned
    execution: Execution

    def report(self, embed_instance: bool = True) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "format": "gcbha.report/1",
            "allocation": self.allocation.to_dict(),
            "plan": self.plan.doc,
            "execution": self.execution.to_dict(),
            "stats": {"allocation_runtime_s": self.allocation.stats.get("runtime_s"),
                      "plan_runtime_s": self.plan.runtime_s, "planner": self.plan.solver,
                      "conflicts": self.plan.conflicts},
        }
        if embed_instance:
            doc["instance"] = instance_to_dict(self.instance)
        return doc


def targets_of(alloc: Allocation) -> dict[int, list[Cell]]:
    """Each agent's route positions in order: what the lifelong planner walks it through."""
    return {a.id: [p.pos for p in a.route] for a in alloc.agents}


def stops_of(alloc: Allocation) -> dict[int, list[tuple[int, str, Cell]]]:
    return {a.id: [(p.task.id, p.kind, p.pos) for p in a.route] for a in alloc.agents}


def routed_tasks(alloc: Allocation) -> list[Task]:
    """The real tasks in the routes (pieces of decomposed tasks are not in the instance)."""
    return [t for a in alloc.agents for t in a.tasks]


def run_once(instance: Instance, config: AllocConfig, time_limit: float,
             solver: str = "dsfc-hcbs") -> RunResult:
    t0 = time.perf_counter()
    alloc = allocate(instance, config)
    wall = time.perf_counter() - t0
    planned = planning.plan_routes(instance, targets_of(alloc), time_limit, solver,
                                   release_times(alloc))
    # the route part of the plan: what the allocator's predicted length stands for
    execution = simulate(instance, planned.route_moves, stops_of(alloc), tick=planned.tick,
                         predicted={a.id: a.predicted_length for a in alloc.agents},
                         tasks=routed_tasks(alloc))
    return RunResult(instance, alloc, wall, planned, execution)


def release_times(alloc: Allocation) -> dict[int, list[float]]:
    """Per agent and route target, the earliest time it may leave the target: a pickup's
    `t_start` (the load is not there before), 0 for a delivery."""
    return {a.id: [p.task.t_start if p.kind == "pickup" else 0.0 for p in a.route]
            for a in alloc.agents}


def estimator_errors(result: RunResult) -> dict[str, float]:
    """For each distance estimator, how far its length of the executed routes is from what the
    agents actually walked: Σ_i |actual_i - estimate_i| / Σ_i actual_i, plus the raw Σ estimate.
    This isolates the estimator from the allocator that chose the routes."""
    inst = result.instance
    actual = {aid: rec.length for aid, rec in result.execution.per_agent.items()}
    total = sum(actual.values())
    out: dict[str, float] = {}
    for name in ESTIMATORS:
        if name == "eq8" and inst.layout is None:
            continue
        d = make_estimator(name, inst.grid, inst.layout)
        est = {a.id: route_length(inst.agent(a.id).pos, a.route, inst.agent(a.id), d)
               for a in result.allocation.agents}
        out[f"pred_{name}"] = sum(est.values())
        out[f"est_error_{name}"] = (sum(abs(actual[i] - est[i]) for i in est) / total
                                    if total else 0.0)
    return out
