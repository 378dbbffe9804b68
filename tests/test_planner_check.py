"""Planner input checks, deadlines, the WDG cover, and each CBS switch keeping optimality."""
from __future__ import annotations

import csv
import itertools
import time
from dataclasses import replace
from pathlib import Path

import pytest

from gcbha.planner import cbs
from gcbha.planner.api import SOLVERS, Budget, PlanningError, plan
from gcbha.planner.prioritized import prioritized
from gcbha.planner.wdg import min_vertex_cover
from gcbha.planner.world import AgentSpec, World
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent

DATA = Path(__file__).parent / "data" / "movingai"
OPEN = GridMap.from_rows(["." * 8] * 6)
CORRIDOR = GridMap.from_rows(["@" * 10, "." * 10, "." * 10, "@" * 10])


def load(name: str, n: int | None = None) -> tuple[World, list[AgentSpec]]:
    world = World(GridMap.read_movingai(DATA / "micro" / f"{name}.map"))
    specs = []
    lines = (DATA / "micro" / f"{name}.scen").read_text().splitlines()[1:]
    for i, line in enumerate(lines[:n] if n else lines):
        f = line.split("\t")
        sx, sy, gx, gy = map(int, f[4:8])
        specs.append(AgentSpec(i, world.flat((sx, sy)), 1, 1, (world.flat((gx, gy)),)))
    return world, specs


# --- bad instances: one line naming the agents, with every solver, before any search -------------
BAD = {
    "shared start": ([Agent(0, (1, 1)), Agent(1, (1, 1))], {0: [(5, 1)], 1: [(6, 2)]},
                     "agents 0 and 1: starts overlap at (1, 1)"),
    "shared goal": ([Agent(0, (1, 1)), Agent(1, (2, 2))], {0: [(5, 1)], 1: [(5, 1)]},
                    "agents 0 and 1: share the goal (5, 1)"),
    "duplicate id": ([Agent(3, (1, 1)), Agent(3, (2, 2))], {3: [(5, 1)]},
                     "duplicate agent id 3"),
    "footprints overlap": ([Agent(0, (1, 1), size=2), Agent(1, (2, 2), size=2)],
                           {0: [(5, 1)], 1: [(2, 4)]}, "agents 0 and 1: starts overlap"),
    "start off the map": ([Agent(0, (9, 1)), Agent(1, (2, 2))], {0: [(5, 1)]},
                          "agent 0: start (9, 1) is off the 8x6 map"),
    "goal off the map": ([Agent(0, (1, 1))], {0: [(5, 7)]}, "agent 0: target 0 (5, 7) is off"),
}


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("case", BAD, ids=str)
def test_bad_instances_are_refused_before_search(case, solver):
    agents, targets, msg = BAD[case]
    began = time.perf_counter()
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")) as exc:
        plan(OPEN, agents, targets, budget=Budget(solver=solver, time_limit=30))
    assert "\n" not in str(exc.value)
    assert time.perf_counter() - began < 10  # refused, not searched for the whole budget


def test_footprint_goals_that_cannot_both_be_held():
    """Two 2x2 agents in a 2-high corridor with goals in the same column: every footprint
    covering one goal overlaps every footprint covering the other."""
    agents = [Agent(0, (0, 1), speed=1, size=2), Agent(1, (8, 1), speed=1, size=2)]
    with pytest.raises(ValueError, match="agents 0 and 1: goals .* cannot both be held"):
        plan(CORRIDOR, agents, {0: [(5, 1)], 1: [(5, 2)]})
    p = plan(CORRIDOR, agents[:1] + [Agent(1, (8, 1), size=2)], {0: [(2, 1)], 1: [(6, 2)]})
    assert p.status == "optimal"


def test_direct_solver_calls_check_too():
    world = World(OPEN)
    same = [AgentSpec(0, 9, 1, 1, (13,)), AgentSpec(1, 10, 1, 1, (13,))]
    r = cbs.solve(world, same, None, cbs.DSFC)
    assert r.status == "infeasible" and "share the goal" in r.reason and r.expanded == 0
    pp = prioritized(world, same)
    assert pp.paths is None and "share the goal" in pp.reason


def test_a_goal_crossed_by_others_keeps_the_plan_valid():
    """Agent 0 settles on (3, 1) at tick 1; agent 1 behind it must step around it through row
    2 (9 + 2 ticks): a target conflict, split on agent 0's settling tick."""
    agents = [Agent(0, (2, 1)), Agent(1, (0, 1))]
    p = plan(CORRIDOR, agents, {0: [(3, 1)], 1: [(9, 1)]}, budget=Budget(solver="dsfc-hcbs"))
    assert p.status == "optimal" and p.soc == 1 + 11


# --- the deadline --------------------------------------------------------------------------------
def test_timeout_is_honoured_and_reports_the_bound():
    world, specs = load("rand10x10_s12", 14)  # 150k+ high-level nodes for plain CBS
    r = cbs.solve(world, specs, None, replace(cbs.PLAIN, deadline=time.perf_counter() + 0.5))
    assert r.status == "timeout" and r.expanded > 0
    assert r.root_cost <= r.lower_bound <= 138  # the known optimum


def test_planning_error_carries_the_bound():
    world, specs = load("rand10x10_s12", 14)
    agents = [Agent(s.id, world.xy(s.start)) for s in specs]
    targets = {s.id: [world.xy(s.goals[0])] for s in specs}
    with pytest.raises(PlanningError) as exc:
        plan(world.grid, agents, targets, budget=Budget(solver="cbs", time_limit=0.3,
                                                        fallback=False))
    assert exc.value.status == "timeout" and exc.value.lower_bound >= 124


# --- the WDG's vertex cover ----------------------------------------------------------------------
def brute_cover(w: dict[tuple[int, int], int]) -> int:
    vs = sorted({v for e in w for v in e})
    top = max(w.values(), default=0)
    best = None
    for xs in itertools.product(range(top + 1), repeat=len(vs)):
        x = dict(zip(vs, xs))
        if all(x[i] + x[j] >= c for (i, j), c in w.items()):
            s = sum(xs)
            best = s if best is None or s < best else best
    return best or 0


@pytest.mark.parametrize("w", [
    {(0, 1): 2},
    {(0, 1): 1, (1, 2): 1, (0, 2): 1},  # triangle: 2, not 3 (one edge per vertex) nor 1
    {(0, 1): 2, (1, 2): 1, (2, 3): 2, (3, 0): 1},
    {(0, 1): 3, (0, 2): 1, (0, 3): 1, (4, 5): 2},
    {(0, 1): 1, (1, 2): 2, (2, 3): 1, (3, 4): 2, (4, 0): 1, (1, 3): 1},
])
def test_min_vertex_cover_is_exact_on_small_graphs(w):
    assert min_vertex_cover(w) == brute_cover(w)


# --- every switch keeps CBS optimal (same SoC on and off) ---------------------------------------
MICRO = [r for r in csv.DictReader(open(DATA / "micro" / "expected_soc.csv"))
         if r["instance"].startswith(("rand8x8", "mapf", "issue"))]


@pytest.mark.parametrize("switch", cbs.SWITCHES)
def test_each_switch_keeps_the_optimum(switch):
    for row in MICRO:
        world, specs = load(row["instance"], int(row["agents"]))
        for value in (True, False):
            opts = replace(cbs.DSFC, **{switch: value}, deadline=time.perf_counter() + 60)
            r = cbs.solve(world, specs, None, opts)
            assert (row["instance"], r.status, r.cost) == (
                row["instance"], "optimal", int(row["optimal_soc"])), (switch, value)


def test_wdg_and_target_reasoning_cut_nodes_on_a_hard_micro():
    world, specs = load("rand10x10_s13", 14)
    full = cbs.solve(world, specs, None, replace(cbs.DSFC, deadline=time.perf_counter() + 60))
    bare = cbs.solve(world, specs, None, replace(cbs.DSFC, wdg=False, target=False,
                                                deadline=time.perf_counter() + 60))
    assert full.cost == 121 and full.status == "optimal"
    if bare.status == "optimal":
        assert bare.cost == 121 and full.expanded <= bare.expanded


# --- the focal mode's bound ----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["rand8x8_s1", "rand8x8_s5", "rand8x8_s8"])
def test_focal_bound_rises_and_holds(name):
    row = next(r for r in MICRO if r["instance"] == name)
    world, specs = load(name, int(row["agents"]))
    r = cbs.solve(world, specs, None, replace(cbs.focal(1.2), deadline=time.perf_counter() + 60))
    opt = int(row["optimal_soc"])
    assert r.status == "bounded"
    assert r.lower_bound <= opt <= r.cost <= 1.2 * r.lower_bound
    # risen above the bound a search starts from: the sum of individual shortest paths
    assert r.lower_bound > int(row["sum_individual_shortest"])


# --- target reasoning's constraints in the low level ---------------------------------------------
def test_min_end_and_forever_constraints():
    from gcbha.planner.astar import search
    from gcbha.planner.constraints import FOREVER, Area, ConstraintTable, MinEnd
    world = World(CORRIDOR)
    spec = AgentSpec(0, world.flat((0, 1)), 1, 1, (world.flat((3, 1)),))
    free = search(world, spec, ConstraintTable(world, 1, ()))
    assert free.cost == 3
    late = search(world, spec, ConstraintTable(world, 1, (MinEnd(0, 5),)))
    assert late.cost == 6  # it may not settle on its goal at or before tick 5
    assert [s for s in late.states if s[0] >= late.cost] == [(late.cost, world.flat((3, 1)))]
    # a cell barred from tick 2 on forever: the agent in row 1 steps around it through row 2
    spec2 = AgentSpec(0, world.flat((0, 1)), 1, 1, (world.flat((6, 1)),))
    table = ConstraintTable(world, 1, (Area(0, (world.flat((4, 1)),), 2, FOREVER),))
    p = search(world, spec2, table)
    assert p.cost == 8 and all(a != world.flat((4, 1)) for t, a in p.states if t >= 2)
