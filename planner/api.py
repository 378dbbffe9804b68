"""The planner as pure functions: `plan()` for a fleet, `plan_leg()` for one robot's next leg.

These are what the planner service wraps unchanged: no IO, no global state; the only clock use
is the time budget. Pass the same `World` between calls to keep its distance fields cached.

Solvers: `dsfc-hcbs` (optimal), `cbs` (plain, optimal), `ecbs` (bounded-suboptimal with weight
`w`, reports the lower bound beside the cost), `prioritized`. When the requested one runs out of
its budget and `fallback` is allowed, prioritized planning answers instead and the plan says so
in `solver` and `fallback`; with `fallback=False` a `PlanningError` is raised.
With more than one target per agent (or `lifelong=True`) the lifelong mode runs: first legs by
the requested solver, later legs one by one against the others' remaining paths (legs.py's
`LegPlanner`, the same core the planner service wraps); `release` times hold an agent on a
target until then (a pickup is not served before the task's `t_start`).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.model import Agent

from . import cbs as cbsmod
from .astar import SearchStats, search
from .check import check_input, path_moves, plan_violation
from .constraints import ConstraintTable, Reservations
from .lifelong import add_parking, lifelong
from .paths import Path
from .plan import AgentPlan, Move, Plan
from .prioritized import prioritized
from .world import AgentSpec, World, ticks_per_unit

SOLVERS = ("dsfc-hcbs", "cbs", "ecbs", "prioritized")


class PlanningError(RuntimeError):
    """No plan within the budget (and no fallback allowed, or the fallback failed too).
    `status`, `lower_bound` and `nodes` say how far the requested solver got."""

    def __init__(self, message: str, status: str = "failed", lower_bound: int | None = None,
                 nodes: int = 0) -> None:
        super().__init__(message)
        self.status = status
        self.lower_bound = lower_bound
        self.nodes = nodes


@dataclass(frozen=True)
class Budget:
    solver: str = "dsfc-hcbs"
    time_limit: float | None = 60.0  # seconds for the whole call
    node_limit: int | None = None  # high-level nodes
    w: float = 1.2  # ecbs suboptimality bound
    fallback: bool = True
    lifelong: bool | None = None  # None: lifelong iff some agent has several targets
    ticks_per_unit: int | None = None  # default: lcm of the speeds (pass the fleet's)
    park: bool = True  # lifelong: finished agents move to a stop that holds no target
    partial: bool = False  # lifelong: return what was planned when some targets are given up

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"budget: unknown solver {self.solver!r}; one of {', '.join(SOLVERS)}")
        if self.w < 1.0:
            raise ValueError(f"budget: w must be >= 1, got {self.w}")


@dataclass(frozen=True)
class ReservedPath:
    """Another agent's committed path, in ticks: moves `[t0, x0, y0, t1, x1, y1]` of its
    `size`×`size` footprint anchor; with `park` it stays at its last cell forever."""

    moves: tuple[Move, ...]
    size: int = 1
    park: bool = True
    owner: int = -1


def _states(world: World, moves, start: Cell | None = None, start_tick: int = 0):
    if not moves:
        return [(start_tick, world.flat(start))] if start is not None else []
    st = [(moves[0][0], world.flat((moves[0][1], moves[0][2])))]
    for t0, x0, y0, t1, x1, y1 in moves:
        a, b = world.flat((x0, y0)), world.flat((x1, y1))
        if a == b:
            for t in range(t0 + 1, t1 + 1):
                st.append((t, a))
        else:
            st.append((t1, b))
    return st


def reservations(world: World, reserved) -> Reservations | None:
    if not reserved:
        return None
    res = Reservations(world.NC)
    for i, r in enumerate(reserved):
        st = _states(world, r.moves)
        if st:  # negative owners: never one of the agents being planned
            res.add_path(-1 - i, Path(world, st, r.size, 1), park=r.park)
    return res


def _agent_plan(world: World, aid: int, path: Path) -> AgentPlan:
    return AgentPlan(aid, path_moves(world, path), list(path.arrivals), path.cost)


def make_specs(world: World, agents: list[Agent], targets: dict[int, list[Cell]],
               tpu: int, start_tick: int = 0) -> list[AgentSpec]:
    specs = []
    for a in agents:
        if not world.grid.in_bounds(tuple(a.pos)):
            raise ValueError(f"agent {a.id}: start {tuple(a.pos)} is off the "
                             f"{world.W}x{world.H} map")
        if a.speed < 1 or tpu % a.speed:
            raise ValueError(f"agent {a.id}: speed {a.speed} does not divide {tpu} ticks per unit")
        if not world.grid.footprint_free(tuple(a.pos), a.size):
            raise ValueError(f"agent {a.id}: footprint {a.size}x{a.size} at {tuple(a.pos)} "
                             "is not free")
        goals = []
        for i, c in enumerate(targets.get(a.id, [])):
            c = (int(c[0]), int(c[1]))
            if not world.grid.in_bounds(c):
                raise ValueError(f"agent {a.id}: target {i} {c} is off the "
                                 f"{world.W}x{world.H} map")
            if not world.grid.is_free(c):
                raise ValueError(f"agent {a.id}: target {i} {c} is not a free cell")
            goals.append(world.flat(c))
        specs.append(AgentSpec(a.id, world.flat(tuple(a.pos)), a.size, tpu // a.speed,
                               tuple(goals), start_t=start_tick))
    return specs


def _options(budget: Budget, deadline: float | None) -> cbsmod.Options:
    base = {"dsfc-hcbs": cbsmod.DSFC, "cbs": cbsmod.PLAIN,
            "ecbs": cbsmod.focal(budget.w)}[budget.solver]
    return replace(base, deadline=deadline, node_limit=budget.node_limit)


def _joint(world: World, specs: list[AgentSpec], res: Reservations | None, budget: Budget,
           deadline: float | None):
    """(paths, solver used, status, lower bound, fallback note, nodes, generated)."""
    note = None
    nodes = generated = 0
    if budget.solver != "prioritized":
        r = cbsmod.solve(world, specs, res, _options(budget, deadline))
        nodes, generated = r.expanded, r.generated
        if r.paths is not None:
            return r.paths, budget.solver, r.status, r.lower_bound, None, nodes, generated
        note = f"{budget.solver}: {r.status} after {r.expanded} nodes" + \
            (f" ({r.reason})" if r.reason else "")
        if not budget.fallback:
            raise PlanningError(note, r.status, r.lower_bound, r.expanded)
        deadline = None  # the fallback gets its chance even when the budget is spent
    pp = prioritized(world, specs, res, deadline=deadline)
    if pp.paths is None:
        why = pp.reason or (f"agent {specs[pp.failed].id} has no path"
                            if pp.failed is not None else "no plan")
        raise PlanningError((note + "; " if note else "") + "prioritized: " + why)
    return pp.paths, "prioritized", "feasible", None, note, nodes, generated


def release_ticks(agents: list[Agent], targets: dict[int, list[Cell]],
                  release: dict[int, list[float]] | None, tpu: int) -> list[list[int]]:
    """Per agent (in `agents` order), the tick before which it may not leave each target."""
    out = []
    for a in agents:
        times = (release or {}).get(a.id, [])
        n = len(targets.get(a.id, []))
        if len(times) > n:
            raise ValueError(f"release: agent {a.id}: {len(times)} times for {n} targets")
        for i, r in enumerate(times):
            if not (r == r and r >= 0 and r != float("inf")):
                raise ValueError(f"release: agent {a.id}: time {i} is {r!r}, not a finite "
                                 "time >= 0")
        out.append([math.ceil(r * tpu - 1e-9) for r in times])
    return out


def plan(grid: GridMap, agents: list[Agent], targets: dict[int, list[Cell]],
         constraints: list[ReservedPath] | None = None, budget: Budget | None = None,
         world: World | None = None, release: dict[int, list[float]] | None = None) -> Plan:
    """Collision-free paths taking every agent through its targets in order.

    `constraints` are other agents' reserved paths to avoid (same tick as this plan).
    `release[agent id][i]` (time units): the agent stays on its target `i` until then.
    Raises ValueError for bad input (one line), PlanningError when no plan is found (with
    `budget.partial`, a lifelong plan that gave up some targets is returned with status
    `partial` and `stats["unfinished"]` saying which and why)."""
    budget = budget or Budget()
    began = time.perf_counter()
    deadline = began + budget.time_limit if budget.time_limit is not None else None
    world = world or World(grid)
    tpu = budget.ticks_per_unit or ticks_per_unit([a.speed for a in agents] or [1])
    specs = make_specs(world, agents, targets, tpu)
    rel = release_ticks(agents, targets, release, tpu)
    res = reservations(world, constraints)
    is_lifelong = budget.lifelong if budget.lifelong is not None else any(
        len(targets.get(a.id, [])) > 1 for a in agents)
    check_input(world, specs, stays=not is_lifelong)
    stats: dict = {}
    if not is_lifelong:
        paths, solver, status, lb, note, nodes, generated = _joint(world, specs, res, budget,
                                                                    deadline)
        replans = 0
    else:
        box: dict = {}

        # the first legs get a quarter of the budget; the later legs are single-agent searches
        first_deadline = None if deadline is None else began + budget.time_limit / 4

        def first_legs(first_specs, r):
            # a joint solver out of time leaves the first legs to the lifelong loop, which
            # plans them one by one as it does every later leg (prioritized, with retries)
            try:
                out = _joint(world, first_specs, r, replace(budget, fallback=False),
                             first_deadline)
            except PlanningError as exc:
                if not budget.fallback:
                    raise
                return None, budget.solver, str(exc), 0, 0
            box["status"], box["lb"] = out[2], out[3]
            return out[0], out[1], out[4], out[5], out[6]

        lr = lifelong(world, add_parking(world, specs) if budget.park else specs, first_legs,
                      res, release=rel, route_len=[len(s.goals) for s in specs],
                      deadline=deadline)
        unfinished = {specs[k].id: why for k, why in lr.unfinished.items()}
        if unfinished and not budget.partial:
            aid, why = next(iter(unfinished.items()))
            raise PlanningError(f"lifelong: agent {aid}: {why}")
        paths, solver, note = lr.paths, "lifelong/" + (lr.initial_solver or "legs"), lr.initial_note
        status = "partial" if unfinished else "feasible"
        lb, nodes, generated, replans = None, lr.nodes, lr.generated, lr.replans
        stats["first_legs_status"] = box.get("status")
        stats["sidings"] = lr.sidings
        stats["legs"] = [asdict(leg) for leg in lr.legs]
        if unfinished:
            stats["unfinished"] = unfinished
        if not unfinished:  # the joint solvers check their own plans; this one is assembled
            bad = plan_violation(world, specs, paths)
            if bad is not None:
                raise PlanningError(f"lifelong: plan rejected by the validator: {bad}")
    soc = sum(p.cost for p in paths)
    return Plan(agents=[_agent_plan(world, s.id, p) for s, p in zip(specs, paths)],
                tick=1.0 / tpu, solver=solver, requested=budget.solver, status=status, soc=soc,
                lower_bound=lb, nodes=nodes, generated=generated, replans=replans,
                runtime_s=time.perf_counter() - began, fallback=note, stats=stats)


def plan_leg(grid: GridMap, agent: Agent, targets: list[Cell],
             reserved: list[ReservedPath] | Reservations | None = None, start: Cell | None = None,
             start_tick: int = 0, ticks_per_unit_: int | None = None,
             world: World | None = None, node_limit: int = 300_000) -> AgentPlan | None:
    """One robot's next leg from `start` (default: its position) at `start_tick`, through
    `targets`, avoiding `reserved` paths; None if there is none. Moves are in ticks of
    1 / `ticks_per_unit_` (default: the robot's speed), starting at `start_tick`."""
    world = world or World(grid)
    tpu = ticks_per_unit_ or agent.speed
    a = replace(agent, pos=tuple(start) if start is not None else tuple(agent.pos))
    spec = make_specs(world, [a], {a.id: list(targets)}, tpu, start_tick)[0]
    res = reserved if isinstance(reserved, Reservations) or reserved is None else \
        reservations(world, reserved)
    table = ConstraintTable(world, spec.size, (), res)
    p = search(world, spec, table, None, node_limit=node_limit, stats=SearchStats())
    return None if p is None else _agent_plan(world, a.id, p)
