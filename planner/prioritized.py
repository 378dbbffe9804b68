"""Prioritized planning: agents one after another, each avoiding the paths of those before it.

The fallback when CBS runs out of its node or time budget: fast and usually good, but neither
optimal nor complete (an early agent parked on a later agent's only way blocks it). On a failure
the blocked agent is moved to the front and the order is tried again, a bounded number of times.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from .astar import SearchStats, Timeout, search
from .check import input_errors, plan_violation
from .constraints import ConstraintTable, Reservations, copy_reservations
from .paths import Path
from .world import AgentSpec, World


@dataclass
class PPResult:
    paths: list[Path] | None
    order: list[int]
    failed: int | None  # index of the agent that could not be planned, if any
    restarts: int
    ll: SearchStats
    reason: str = ""  # why there is no plan, when it is not one agent's missing path


def default_order(world: World, specs: list[AgentSpec]) -> list[int]:
    """Larger first, then faster, then the one with the longest way to go."""
    def dist(k: int) -> int:
        s = specs[k]
        if not s.goals:
            return 0
        return world.hfield(s.goals[0], s.size)[s.start]
    return sorted(range(len(specs)), key=lambda k: (-specs[k].size, specs[k].period, -dist(k), k))


def prioritized(world: World, specs: list[AgentSpec], reserved: Reservations | None = None,
                order: list[int] | None = None, deadline: float | None = None,
                max_restarts: int | None = None, ll_node_limit: int = 300_000) -> PPResult:
    errs = input_errors(world, specs, stays=True)
    if errs:
        return PPResult(None, list(order or ()), None, 0, SearchStats(), errs[0])
    order = list(order) if order is not None else default_order(world, specs)
    max_restarts = len(specs) if max_restarts is None else max_restarts
    stats = SearchStats()
    restarts = 0
    while True:
        res = copy_reservations(reserved, world.NC)
        paths: list = [None] * len(specs)
        failed = None
        for k in order:
            if deadline is not None and time.perf_counter() > deadline:
                return PPResult(None, order, k, restarts, stats)
            table = ConstraintTable(world, specs[k].size, (), res)
            try:
                p = search(world, specs[k], table, None, node_limit=ll_node_limit, stats=stats,
                           deadline=deadline)
            except Timeout:
                return PPResult(None, order, k, restarts, stats, "out of time")
            if p is None:
                failed = k
                break
            paths[k] = p
            res.add_path(k, p, park=True)
        if failed is None:
            bad = plan_violation(world, specs, paths)
            if bad is not None:
                return PPResult(None, order, None, restarts, stats, f"invalid plan: {bad}")
            return PPResult(paths, order, None, restarts, stats)
        if restarts >= max_restarts or order[0] == failed:
            return PPResult(None, order, failed, restarts, stats)
        restarts += 1
        order.remove(failed)
        order.insert(0, failed)
