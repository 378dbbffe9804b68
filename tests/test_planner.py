"""Planner: optimal sums of costs on known instances, heterogeneous agents, validation, files."""
from __future__ import annotations

import csv
import random
from pathlib import Path

import pytest

from gcbha.planner import cbs
from gcbha.planner.api import Budget, ReservedPath, plan, plan_leg
from gcbha.planner.planfile import PlanFormatError, plan_to_dict, read_plan, write_plan
from gcbha.planner.validate import validate
from gcbha.planner.world import AgentSpec, World
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent

DATA = Path(__file__).parent / "data" / "movingai"  # a copy of the shared MovingAI data (README.md there)
WAREHOUSE = DATA / "maps" / "warehouse-10-20-10-2-1.map"


def load_scen(map_path: Path, scen_path: Path, n: int) -> tuple[World, list[AgentSpec]]:
    world = World(GridMap.read_movingai(map_path))
    specs = []
    for i, line in enumerate(scen_path.read_text().splitlines()[1:1 + n]):
        f = line.split("\t")
        sx, sy, gx, gy = map(int, f[4:8])
        specs.append(AgentSpec(i, world.flat((sx, sy)), 1, 1, (world.flat((gx, gy)),)))
    return world, specs


def solved(world, specs, options, limit=120.0):  # generous: the machine may be loaded
    import time
    from dataclasses import replace
    return cbs.solve(world, specs, None, replace(options, deadline=time.perf_counter() + limit))


def check_paths(world, specs, paths) -> None:
    """The independent validator agrees the paths are conflict-free and reach the goals."""
    agents = [Agent(s.id, world.xy(s.start), speed=1, size=s.size) for s in specs]
    from gcbha.planner.api import path_moves
    moves = {s.id: path_moves(world, p) for s, p in zip(specs, paths)}
    targets = {s.id: [world.xy(g) for g in s.goals] for s in specs}
    assert validate(world.grid, agents, moves, 1.0, targets) == []


# --- micro instances with proven optima ---------------------------------------------------------
MICRO = list(csv.DictReader(open(DATA / "micro" / "expected_soc.csv")))
HARD = {"rand10x10_s12", "rand10x10_s14"}  # 100k+ high-level nodes for plain CBS
SLOW_FOR_PLAIN = HARD | {"rand10x10_s13", "rand10x10_s15"}


@pytest.mark.parametrize("row", [r for r in MICRO if r["instance"] not in HARD],
                         ids=lambda r: r["instance"])
def test_micro_dsfc_optimal(row):
    name = row["instance"]
    world, specs = load_scen(DATA / "micro" / f"{name}.map", DATA / "micro" / f"{name}.scen",
                             int(row["agents"]))
    r = solved(world, specs, cbs.DSFC)
    assert r.status == "optimal"
    assert r.cost == int(row["optimal_soc"])
    assert r.root_cost == int(row["sum_individual_shortest"])
    check_paths(world, specs, r.paths)


@pytest.mark.parametrize("row", [r for r in MICRO if r["instance"] not in SLOW_FOR_PLAIN],
                         ids=lambda r: r["instance"])
def test_micro_plain_cbs_and_ecbs(row):
    name = row["instance"]
    world, specs = load_scen(DATA / "micro" / f"{name}.map", DATA / "micro" / f"{name}.scen",
                             int(row["agents"]))
    r = solved(world, specs, cbs.PLAIN)
    assert (r.status, r.cost) == ("optimal", int(row["optimal_soc"]))
    from dataclasses import replace
    e = solved(world, specs, replace(cbs.PLAIN, w=1.2))
    assert e.status == "bounded"
    assert e.lower_bound <= int(row["optimal_soc"]) <= e.cost <= 1.2 * e.lower_bound
    check_paths(world, specs, e.paths)


# --- MovingAI warehouse scenarios against CBSH2-RTC's proven optima ------------------------------
def reference(scen: int, agents: int) -> dict:
    for r in csv.DictReader(open(DATA / "reference_soc_cbsh2rtc.csv")):
        if (r["map"], r["scen_type"], r["scen_id"], r["agents"]) == (
                "warehouse-10-20-10-2-1", "random", str(scen), str(agents)):
            return r
    raise KeyError((scen, agents))


@pytest.mark.parametrize("scen,agents,options", [
    (1, 30, "cbs"), (4, 30, "cbs"), (7, 30, "cbs"), (1, 20, "cbs"),
    (1, 30, "dsfc"), (4, 30, "dsfc"), (7, 30, "dsfc"),
    (2, 30, "dsfc"), (5, 30, "dsfc"), (9, 30, "dsfc"),  # need rectangle reasoning
])
def test_warehouse_reference_soc(scen, agents, options):
    world, specs = load_scen(WAREHOUSE, DATA / "scen-random" /
                             f"warehouse-10-20-10-2-1-random-{scen}.scen", agents)
    ref = reference(scen, agents)
    r = solved(world, specs, cbs.PLAIN if options == "cbs" else cbs.DSFC, limit=60)
    assert r.status == "optimal"
    assert r.cost == int(ref["soc"])
    assert r.root_cost == int(ref["sum_individual_shortest"])
    check_paths(world, specs, r.paths)


# --- heterogeneous agents ---------------------------------------------------------------------
AISLE = GridMap.from_rows(["@@@@@@@@@@@@",
                           "............",
                           "............",
                           "............",
                           "@@@@@@@@@@@@"])


@pytest.mark.parametrize("solver", ["dsfc-hcbs", "cbs", "ecbs", "prioritized"])
def test_large_and_small_agent_pass_in_an_aisle(solver):
    """A 2×2 fast robot and a 1×1 slow one cross in a 3-wide aisle."""
    agents = [Agent(0, (0, 1), speed=2, size=2), Agent(1, (11, 2), speed=1, size=1)]
    targets = {0: [(11, 2)], 1: [(0, 2)]}
    p = plan(AISLE, agents, targets, budget=Budget(solver=solver, time_limit=20))
    assert p.solver == solver and p.tick == 0.5
    moves = {a.id: a.moves for a in p.agents}
    assert validate(AISLE, agents, moves, p.tick, targets) == []
    big = p.agent(0)
    assert big.end in ((10, 1), (10, 2))  # its footprint covers the target
    if solver in ("dsfc-hcbs", "cbs"):
        assert p.status == "optimal" and p.lower_bound == p.soc
    # the small one must leave the big one's two rows; a delay of a few ticks at most
    individual = 10 + 2 * 11
    assert individual <= p.soc <= individual + 6
    opt = plan(AISLE, agents, targets, budget=Budget(solver="cbs")).soc
    assert p.soc >= opt


def random_instance(seed: int):
    rng = random.Random(seed)
    rows = ["".join("@" if rng.random() < 0.1 else "." for _ in range(12)) for _ in range(12)]
    grid = GridMap.from_rows(rows)
    agents, taken, targets = [], set(), {}
    for i in range(5):
        size = 2 if i % 3 == 0 else 1
        speed = 2 if size == 2 else rng.choice([1, 2])
        cells = [c for c in grid.free_cells(size)
                 if not {(c[0] + dx, c[1] + dy) for dx in range(size) for dy in range(size)}
                 & taken]
        if not cells:
            continue
        c = rng.choice(cells)
        taken |= {(c[0] + dx, c[1] + dy) for dx in range(size) for dy in range(size)}
        agents.append(Agent(i, c, speed=speed, size=size))
    world = World(grid)
    chosen: list = []
    for a in agents:  # a reachable target for each, apart from the others' targets
        field = world.exact.field(a.pos, a.size)
        reach = [c for c in grid.free_cells(1) if field[c[1], c[0]] < 1e9
                 and all(abs(c[0] - d[0]) + abs(c[1] - d[1]) > 3 for d in chosen)]
        if reach:
            chosen.append(rng.choice(reach))
            targets[a.id] = [chosen[-1]]
    return grid, agents, targets


@pytest.mark.parametrize("seed", range(6))
def test_random_heterogeneous_plans_are_valid(seed):
    grid, agents, targets = random_instance(seed)
    for solver in ("dsfc-hcbs", "prioritized"):
        try:
            p = plan(grid, agents, targets, budget=Budget(solver=solver, time_limit=3))
        except Exception as exc:  # a random instance may be unsolvable: the error says why
            assert "no path" in str(exc) or "prioritized" in str(exc)
            continue
        moves = {a.id: a.moves for a in p.agents}
        assert validate(grid, agents, moves, p.tick, targets) == []
        assert p.solver in (solver, "prioritized")
        if p.solver != solver:
            assert p.fallback  # a fallback is always said


def test_multi_target_one_shot_visits_in_order():
    agents = [Agent(0, (1, 1)), Agent(1, (10, 3))]
    targets = {0: [(10, 1), (1, 3)], 1: [(1, 2), (11, 2)]}
    p = plan(AISLE, agents, targets, budget=Budget(solver="dsfc-hcbs", lifelong=False))
    moves = {a.id: a.moves for a in p.agents}
    assert validate(AISLE, agents, moves, p.tick, targets) == []
    assert all(len(a.arrivals) == 2 and a.arrivals == sorted(a.arrivals) for a in p.agents)


def test_plan_leg_avoids_reserved_paths():
    agent = Agent(0, (0, 2))
    other = ReservedPath(tuple((t, 11 - t, 2, t + 1, 10 - t, 2) for t in range(11)), park=True)
    leg = plan_leg(AISLE, agent, [(11, 2)], [other])
    assert leg is not None and leg.end == (11, 2)
    a2 = Agent(1, (11, 2))
    moves = {0: leg.moves, 1: list(other.moves)}
    # the reserved agent ends at (0, 2)... the leg's start; it had to leave first: validate both
    assert validate(AISLE, [agent, a2], moves, 1.0) == []


# --- validator and plan files -------------------------------------------------------------------
def test_validator_reports_collisions_swaps_and_bad_moves():
    a, b = Agent(0, (0, 2)), Agent(1, (1, 2))
    swap = {0: [(0, 0, 2, 1, 1, 2)], 1: [(0, 1, 2, 1, 0, 2)]}
    assert any("swaps" in v.message for v in validate(AISLE, [a, b], swap, 1.0))
    meet = {0: [(0, 0, 2, 1, 1, 2)], 1: [(0, 1, 2, 1, 1, 2)]}
    assert validate(AISLE, [a, b], meet, 1.0)[0].tick == 1
    jump = {0: [(0, 0, 2, 1, 2, 2)], 1: []}
    assert "adjacent" in validate(AISLE, [a, b], jump, 1.0)[0].message
    slow = {0: [(0, 0, 2, 1, 0, 3)], 1: []}
    assert "ticks" in str(validate(AISLE, [a, b], slow, 0.5)[0])
    wall = {0: [(0, 0, 2, 1, 0, 1), (1, 0, 1, 2, 0, 0)], 1: []}
    assert "not free" in validate(AISLE, [a, b], wall, 1.0)[0].message
    big = Agent(2, (4, 1), size=2)
    mid = {2: [(0, 4, 1, 1, 5, 1)], 0: [(0, 0, 2, 1, 1, 2)]}
    assert validate(AISLE, [a, big], mid, 1.0) == []
    assert "target" in validate(AISLE, [a], {0: []}, 1.0, {0: [(3, 3)]})[0].message


def test_slow_agent_holds_both_cells_while_moving():
    slow, fast = Agent(0, (0, 2), speed=1), Agent(1, (2, 1), speed=2)
    moves = {0: [(0, 0, 2, 2, 1, 2)], 1: [(0, 2, 1, 1, 1, 1), (1, 1, 1, 2, 0, 1),
                                          (2, 0, 1, 3, 0, 2)]}
    # the fast one steps into (0, 2) at tick 3, after the slow one has left it at tick 2: fine
    assert validate(AISLE, [slow, fast], moves, 0.5) == []
    moves[1] = [(0, 2, 1, 1, 1, 1), (1, 1, 1, 2, 1, 2)]  # (1, 2) at tick 2: slow one arrives
    assert validate(AISLE, [slow, fast], moves, 0.5)[0].tick == 2
    moves[1] = [(0, 2, 1, 1, 1, 1), (1, 1, 1, 2, 0, 1), (2, 0, 1, 3, 0, 2)]
    moves[0] = [(0, 0, 2, 1, 0, 2), (1, 0, 2, 3, 1, 2)]  # mid-move at tick 2: holds (0, 2) too
    assert validate(AISLE, [slow, fast], moves, 0.5) == []
    moves[1] = [(0, 2, 1, 1, 1, 1), (1, 1, 1, 2, 0, 1), (2, 0, 1, 3, 0, 2)]
    moves[0] = [(0, 0, 2, 2, 0, 2), (2, 0, 2, 4, 1, 2)]  # leaves at tick 2: (0, 2) held to 3
    assert validate(AISLE, [slow, fast], moves, 0.5)[0].tick == 3


def test_plan_file_round_trip_and_errors(tmp_path):
    agents = [Agent(0, (0, 1), speed=2, size=2), Agent(1, (11, 2), speed=1)]
    p = plan(AISLE, agents, {0: [(11, 2)], 1: [(0, 2)]}, budget=Budget(solver="cbs"))
    f = tmp_path / "p.json"
    write_plan(f, p)
    q = read_plan(f)
    assert plan_to_dict(q) == plan_to_dict(p)
    assert q.tick == 0.5 and q.solver == "cbs" and q.soc == p.soc
    f.write_text('{"format": "gcbha.plan/1", "tick": 1, "agents": [{"id": 0, "moves": [[1]]}]}')
    with pytest.raises(PlanFormatError, match=r"agents\[0\]\.moves\[0\]"):
        read_plan(f)
    f.write_text("{")
    with pytest.raises(PlanFormatError, match="invalid JSON"):
        read_plan(f)


def test_budget_and_fallback_are_reported():
    rng = random.Random(3)
    grid = GridMap.from_rows(["." * 8] * 8)
    cells = rng.sample([(x, y) for x in range(8) for y in range(8)], 24)
    agents = [Agent(i, cells[i]) for i in range(12)]
    targets = {i: [cells[12 + i]] for i in range(12)}
    p = plan(grid, agents, targets, budget=Budget(solver="cbs", node_limit=1))
    if p.solver != "cbs":
        assert p.solver == "prioritized" and "node-limit" in p.fallback
    with pytest.raises(ValueError, match="unknown solver"):
        Budget(solver="magic")
    from gcbha.planner.api import PlanningError
    tight = Budget(solver="cbs", node_limit=0, fallback=False)
    clash = {0: [(1, 1)], 1: [(1, 1)]}
    with pytest.raises(ValueError, match="agents 0 and 1: share the goal"):
        plan(grid, agents[:2], clash, budget=tight)
    with pytest.raises(PlanningError):  # a budget of no nodes: no plan, and no fallback
        plan(grid, agents, targets, budget=tight)
