"""Random instances with the parameters of the paper's Table III.

Fleet: small agents (speed 1, capacity 100, 1×1, general cargo) and a share of large ones
(speed 2, capacity 200, 2×2, general and special cargo). With at least two agents and a positive
share there is always at least one large agent, so that special-cargo tasks have a carrier; the
large ones are chosen at random among the ids. Tasks: general requests uniform integers in
[10, 50]; a share of large tasks with requests in (200, 300] (general cargo; an allocator
decomposes them, Alg. 2); a share of special-cargo tasks with requests in [10, 50];
value = 10 × request, or 100 for every task when capacities are ignored.

Places. On a warehouse (a `Layout` is known), pickups are drawn from `layout.pickup_cells()` and
deliveries from `layout.endpoint_cells()`; on any other map (a MovingAI file) both are random free
cells, distinct per task. Only cells of the largest region the biggest footprint of the fleet can
roam are used, so every target is reachable by every agent. Agent starts are random anchors in that
region whose footprints fit and do not overlap each other.

Time windows (time units; one small agent moves one cell per unit). With `d_j` the exact grid
distance pickup → delivery of task `j` for a 1×1 agent, and `r_j` the exact 1×1 distance to `j`'s
pickup from the nearest start cell (any cell of the footprint) of an agent that may carry `j`'s
cargo:

- `trips`: the single-agent trips the work needs, `ceil(request / smallest capacity)` per task
  (1 per task when capacities are ignored); special trips are counted apart for their carriers;
- `cycle = 2 × mean(d_j)`: one loaded leg plus an empty leg of about the same length;
- horizon `H = cycle × max(ceil(trips / agents), ceil(special trips / special carriers))`;
- `t_start ~ U{0, ..., floor(release × H)}` (default `release = 0.5`);
- `t_end = t_start + r_j + d_j + U{0, ..., floor(slack × H)}` (default `slack = 0.5`).

So every window is at least as long as its direct trip at speed 1, and the nearest eligible agent,
doing nothing else, can reach the pickup by `t_start + r_j` and deliver `d_j` later. (A 2×2 agent's
detours are longer than a 1×1 agent's, but it moves at speed 2; on the warehouse maps that more
than makes up for them, which tests/test_scenarios_generate.py checks with exact per-footprint
distances; on arbitrary maps it is not guaranteed.) The slack, proportional to the number of trips
each agent must make, lets a fleet that works the tasks in deadline order meet most of them: a
greedy earliest-deadline-first fleet meets about 95% of the trips on Table III's (tasks, agents)
points, and the test asks for at least 80%.

Every Table III figure (agent types, request ranges, value per request, shares) is a keyword
argument, so the command line can override it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .grid import Cell, GridMap
from .limits import LIMITS
from .model import (GENERAL, SPECIAL, UNIFORM_VALUE, VALUE_PER_REQUEST, Agent, Instance, Params,
                    Task)
from .warehouse import Layout, warehouse


@dataclass(frozen=True)
class AgentType:
    speed: int
    capacity: float
    size: int
    cargo: tuple[str, ...]


SMALL = AgentType(speed=1, capacity=100.0, size=1, cargo=(GENERAL,))
LARGE = AgentType(speed=2, capacity=200.0, size=2, cargo=(GENERAL, SPECIAL))
GENERAL_REQUEST = (10, 50)  # inclusive
LARGE_REQUEST = (201, 300)  # inclusive: (200, 300] in integers
GENERATOR = "gcbha.generate/table3"  # names the generator in an instance's `generator` record


def generate_instance(rng: np.random.Generator, n_agents: int, n_tasks: int,
                      grid: GridMap | None = None, layout: Layout | None = None,
                      capacity: bool = True, large_agent_share: float = 0.1,
                      large_task_share: float = 0.1, special_share: float = 0.1,
                      lam: float = 0.1, request_group: float = 50.0,
                      release: float = 0.5, slack: float = 0.5, *,
                      small: AgentType = SMALL, large: AgentType = LARGE,
                      general_request: tuple[int, int] = GENERAL_REQUEST,
                      large_request: tuple[int, int] = LARGE_REQUEST,
                      value_per_request: float = VALUE_PER_REQUEST,
                      uniform_value: float = UNIFORM_VALUE) -> Instance:
    """A Table III instance; the same generator state gives the same instance.

    Without `grid` the map is `warehouse(layout)` (the paper's 80×80 by default). Request ranges
    are inclusive integer ranges. Raises ValueError for arguments out of range or a map too
    small for the fleet."""
    _check(n_agents, n_tasks, large_agent_share, large_task_share, special_share, release, slack)
    _check_types(small, large, general_request, large_request, value_per_request, uniform_value)
    own_map = grid is None
    if grid is None:
        grid, layout = warehouse(layout)
    elif layout is not None and not np.array_equal(layout.blocked(), grid.blocked):
        raise ValueError("layout: does not match the grid")

    n_large = large_agent_count(n_agents, large_agent_share)
    types = [small] * n_agents
    for i in rng.choice(n_agents, size=n_large, replace=False):
        types[int(i)] = large
    region = _roaming_region(grid, max(t.size for t in types))
    agents = _place_agents(rng, grid, region, types)

    covered = _covered(region, max(t.size for t in types))
    if layout is not None:
        pickups = [c for c in layout.pickup_cells() if covered[c[1], c[0]]]
        deliveries = [c for c in layout.endpoint_cells() if covered[c[1], c[0]]]
    else:
        pickups = deliveries = [(int(x), int(y)) for y, x in np.argwhere(covered)]
    if not pickups or not deliveries or len(set(pickups) | set(deliveries)) < 2:
        raise ValueError("map: too few reachable cells for pickups and deliveries")

    kinds = _task_kinds(rng, n_tasks, large_task_share, special_share)
    tasks = []
    for j, kind in enumerate(kinds):
        pickup = pickups[int(rng.integers(len(pickups)))]
        delivery = pickup
        while delivery == pickup:
            delivery = deliveries[int(rng.integers(len(deliveries)))]
        lo, hi = large_request if kind == "large" else general_request
        request = float(rng.integers(lo, hi + 1))
        value = value_per_request * request if capacity else uniform_value
        cargo = SPECIAL if kind == "special" else GENERAL
        tasks.append(Task(id=j, pickup=pickup, delivery=delivery, t_start=0.0, t_end=0.0,
                          request=request, cargo=cargo, value=value))
    tasks = _with_windows(rng, grid, agents, tasks, capacity, release, slack)
    record = {"program": GENERATOR, "seed": None, "agents": n_agents, "tasks": n_tasks,
              "map": "warehouse" if own_map else "given", "capacity": capacity,
              "large_agent_share": large_agent_share, "large_task_share": large_task_share,
              "special_share": special_share, "lambda": lam, "request_group": request_group,
              "release": release, "slack": slack, "small": _type_record(small),
              "large": _type_record(large), "general_request": list(general_request),
              "large_request": list(large_request), "value_per_request": value_per_request,
              "uniform_value": uniform_value}
    return Instance(grid=grid, agents=agents, tasks=tasks,
                    params=Params(lam=lam, request_group=request_group, capacity=capacity),
                    layout=layout, generator=record)


def seeded_instance(seed: int, n_agents: int, n_tasks: int, **kwargs: Any) -> Instance:
    """`generate_instance` from `np.random.default_rng(seed)`, with the seed in its generator
    record: the record then says everything needed to make the same instance again."""
    instance = generate_instance(np.random.default_rng(seed), n_agents, n_tasks, **kwargs)
    instance.generator = {**(instance.generator or {}), "seed": seed}
    return instance


def _type_record(t: AgentType) -> dict[str, Any]:
    return {"speed": t.speed, "capacity": t.capacity, "size": t.size, "cargo": list(t.cargo)}


def large_agent_count(n_agents: int, share: float) -> int:
    """`round(share × n)`, but at least one when `n ≥ 2` and `share > 0` (special cargo needs a
    carrier); a single agent is small unless `share ≥ 0.5`."""
    n = min(n_agents, math.floor(share * n_agents + 0.5))
    if share > 0 and n_agents >= 2:
        n = max(n, 1)
    return n


def window_horizon(tasks: list[Task], agents: list[Agent], direct: list[float],
                   capacity: bool) -> float:
    """H of the module docstring: the time each agent needs for its share of the trips."""
    if not tasks:
        return 0.0
    smallest = min(a.capacity for a in agents)
    def trips(t: Task) -> int:
        return math.ceil(t.request / smallest) if capacity and smallest > 0 else 1
    cycle = 2.0 * float(np.mean(direct))
    per_agent = math.ceil(sum(trips(t) for t in tasks) / len(agents))
    carriers = [a for a in agents if SPECIAL in a.cargo]
    special = [t for t in tasks if t.cargo == SPECIAL]
    if carriers and special:
        per_agent = max(per_agent, math.ceil(sum(trips(t) for t in special) / len(carriers)))
    return cycle * per_agent


# --- helpers ---------------------------------------------------------------------------------
def _check(n_agents: int, n_tasks: int, *shares: float) -> None:
    if not 1 <= n_agents <= LIMITS.max_agents:
        raise ValueError(f"agents: need 1 to {LIMITS.max_agents} agents, got {n_agents}")
    if not 0 <= n_tasks <= LIMITS.max_tasks:
        raise ValueError(f"tasks: need 0 to {LIMITS.max_tasks} tasks, got {n_tasks}")
    names = ("large agent share", "large task share", "special share", "release", "slack")
    for name, share in zip(names, shares):
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"{name}: must be in [0, 1], got {share:g}")
    if shares[1] + shares[2] > 1.0:
        raise ValueError("large task share + special share: must be at most 1")


def _check_types(small: AgentType, large: AgentType, general: tuple[int, int],
                 big: tuple[int, int], per_request: float, uniform: float) -> None:
    for name, t in (("small agents", small), ("large agents", large)):
        if not (1 <= t.speed <= LIMITS.max_speed and 1 <= t.size <= LIMITS.max_size):
            raise ValueError(f"{name}: speed must be in 1..{LIMITS.max_speed} and size in "
                             f"1..{LIMITS.max_size}")
        if not 0 < t.capacity <= LIMITS.max_capacity:
            raise ValueError(f"{name}: capacity must be positive and at most "
                             f"{LIMITS.max_capacity:g}")
        if not t.cargo:
            raise ValueError(f"{name}: must carry at least one cargo type")
    fast, slow = max(small.speed, large.speed), min(small.speed, large.speed)
    if fast % slow:
        raise ValueError(f"speeds: {slow} does not divide {fast} (the planner needs whole ticks "
                         "per cell)")
    for name, (lo, hi) in (("general request", general), ("large request", big)):
        if not 0 < lo <= hi <= LIMITS.max_request:
            raise ValueError(f"{name}: need 0 < low <= high <= {LIMITS.max_request:g}, "
                             f"got [{lo}, {hi}]")
    if per_request < 0 or uniform < 0:
        raise ValueError("value: must not be negative")


def _roaming_region(grid: GridMap, size: int) -> np.ndarray:
    """Anchors of the largest 4-connected region where a size×size footprint fits."""
    from scipy import ndimage  # here, not at the top: `gcbha instance --help` needs no scipy

    labels, n = ndimage.label(grid.fits(size))
    if n == 0:
        raise ValueError(f"map: no place where a {size}x{size} agent fits")
    counts = np.bincount(labels.ravel())[1:]
    return labels == int(np.argmax(counts)) + 1


def _covered(anchors: np.ndarray, size: int) -> np.ndarray:
    """Cells covered by some footprint anchored in `anchors`: reachable for every smaller agent."""
    out = anchors.copy()
    for dy in range(size):
        for dx in range(size):
            if dx or dy:
                out[dy:, dx:] |= anchors[: anchors.shape[0] - dy, : anchors.shape[1] - dx]
    return out


def _place_agents(rng: np.random.Generator, grid: GridMap, region: np.ndarray,
                  types: list[AgentType]) -> list[Agent]:
    """Random distinct starts with non-overlapping footprints; large agents first (harder to fit)."""
    big = max(t.size for t in types)
    occupied = np.zeros_like(grid.blocked)
    candidates: dict[int, list[Cell]] = {}
    cursor: dict[int, int] = {}
    for size in sorted({t.size for t in types}):
        allowed = (_covered(region, big) if size < big else region) & grid.fits(size)
        cells = [(int(x), int(y)) for y, x in np.argwhere(allowed)]
        candidates[size] = [cells[i] for i in rng.permutation(len(cells))]
        cursor[size] = 0
    pos: dict[int, Cell] = {}
    for i in sorted(range(len(types)), key=lambda i: -types[i].size):
        k = types[i].size
        while True:
            if cursor[k] >= len(candidates[k]):
                raise ValueError(f"map: no room for {len(types)} agents")
            x, y = candidates[k][cursor[k]]
            cursor[k] += 1
            if not occupied[y: y + k, x: x + k].any():
                occupied[y: y + k, x: x + k] = True
                pos[i] = (x, y)
                break
    return [Agent(id=i, pos=pos[i], capacity=t.capacity, cargo=t.cargo, speed=t.speed,
                  size=t.size) for i, t in enumerate(types)]


def _task_kinds(rng: np.random.Generator, n: int, large: float, special: float) -> list[str]:
    n_large = math.floor(large * n + 0.5)
    n_special = min(n - n_large, math.floor(special * n + 0.5))
    kinds = ["large"] * n_large + ["special"] * n_special + ["general"] * (n - n_large - n_special)
    return [kinds[i] for i in rng.permutation(n)]


def _with_windows(rng: np.random.Generator, grid: GridMap, agents: list[Agent], tasks: list[Task],
                  capacity: bool, release: float, slack: float) -> list[Task]:
    if not tasks:
        return tasks
    direct = _pair_distances(grid, [(t.pickup, t.delivery) for t in tasks])
    horizon = window_horizon(tasks, agents, direct, capacity)
    reach: dict[str, np.ndarray] = {}
    for cargo in sorted({t.cargo for t in tasks}):
        starts = [c for a in agents if a.carries(cargo) for c in _footprint(a)]
        reach[cargo] = grid.distances_from(starts) if starts else np.zeros_like(grid.blocked, float)
    out = []
    for t, d in zip(tasks, direct):
        r = float(reach[t.cargo][t.pickup[1], t.pickup[0]])
        t_start = float(rng.integers(0, math.floor(release * horizon) + 1))
        extra = float(rng.integers(0, math.floor(slack * horizon) + 1))
        out.append(Task(id=t.id, pickup=t.pickup, delivery=t.delivery, t_start=t_start,
                        t_end=t_start + math.ceil(r) + math.ceil(d) + extra, request=t.request,
                        cargo=t.cargo, value=t.value, parent=t.parent))
    return out


def _pair_distances(grid: GridMap, pairs: list[tuple[Cell, Cell]]) -> list[float]:
    """Exact 1×1 distances, one breadth-first search per distinct delivery cell."""
    fields: dict[Cell, np.ndarray] = {}
    out = []
    for a, b in pairs:
        if b not in fields:
            fields[b] = grid.distances_from([b])
        out.append(float(fields[b][a[1], a[0]]))
    return out


def _footprint(agent: Agent) -> list[Cell]:
    x, y = agent.pos
    return [(x + dx, y + dy) for dy in range(agent.size) for dx in range(agent.size)]
