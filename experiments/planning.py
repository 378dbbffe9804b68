"""The experiments' one door to the planner: routes in, timed moves (`gcbha.plan/1`) out.

`gcbha.planner.api.plan` in lifelong mode takes each agent through its route's cells in order:
the first legs jointly by the requested solver (DSFC-HCBS by default) within a quarter of the
time limit (prioritized planning if that runs out, then leg by leg), every later leg by the
planner's `LegPlanner` against the others' reserved paths, each agent held on a pickup until
the task's `t_start` (the release times), and finished agents parked off every target. What
could not be planned within the time limit is reported (status `partial`), not hidden.

Two lengths come out of it: the route part (moves up to each agent's last route target, what
an allocator's predicted length estimates) and the total (including the parking moves).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from gcbha.planner.api import SOLVERS, Budget, PlanningError, plan
from gcbha.planner.planfile import plan_to_dict
from gcbha.planner.validate import validate as check
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Instance

Move = tuple[int, int, int, int, int, int]


class PlanningFailed(RuntimeError):
    """The planner returned no usable plan (not even its fallback's)."""


@dataclass
class Planned:
    moves: dict[int, list[Move]]  # the whole plan, parking included
    route_moves: dict[int, list[Move]]  # each agent's moves up to its last route target
    tick: float
    runtime_s: float
    solver: str
    status: str
    replans: int | None = None
    conflicts: int | None = None  # violations the plan validator found (None: not checked)
    targets_reached: int = 0
    doc: dict[str, Any] = field(default_factory=dict)

    @property
    def total_moved(self) -> int:
        return sum(1 for ms in self.moves.values() for m in ms if (m[1], m[2]) != (m[4], m[5]))


def plan_routes(instance: Instance, targets: dict[int, list[Cell]], time_limit: float,
                solver: str = "dsfc-hcbs", release: dict[int, list[float]] | None = None,
                validate: bool = True) -> Planned:
    if solver not in SOLVERS:
        raise ValueError(f"solver: unknown {solver!r}; choose one of {', '.join(SOLVERS)}")
    t0 = time.perf_counter()
    try:
        result = plan(instance.grid, instance.agents, targets, release=release,
                      budget=Budget(solver=solver, time_limit=time_limit, lifelong=True,
                                    partial=True))
    except PlanningError as exc:
        raise PlanningFailed(f"planner: {exc}") from None
    runtime = time.perf_counter() - t0
    result.runtime_s = runtime
    moves = {a.id: list(a.moves) for a in result.agents}
    route_moves, reached = {}, 0
    for a in result.agents:
        n = len(targets.get(a.id, []))
        reached += min(n, len(a.arrivals))
        done = a.arrivals[:n]  # the route's targets reached (a parking stop comes after)
        route_moves[a.id] = [m for m in a.moves if m[3] <= done[-1]] if n and done else []
    conflicts = None
    if validate:
        conflicts = len(check(instance.grid, instance.agents, moves, result.tick))
    label = result.solver + (" (fallback)" if result.fallback else "")
    return Planned(moves=moves, route_moves=route_moves, tick=result.tick, runtime_s=runtime,
                   solver=label, status=result.status, replans=result.replans,
                   conflicts=conflicts, targets_reached=reached, doc=plan_to_dict(result))
