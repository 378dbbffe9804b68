"""The planner's shortcuts for scale: the windowed joint-MDD walk, the goal-cover test of target
conflicts, the low level's flood cap, the shared per-constraint-set memo, and focal mode's own
low-level bound. Each is checked against the plain computation it replaces."""
from __future__ import annotations

import csv
import itertools
import random
import time
from dataclasses import replace
from pathlib import Path

import pytest

from gcbha.planner import cbs
from gcbha.planner.astar import CAT, search
from gcbha.planner.constraints import Area, ConstraintTable
from gcbha.planner.mdd import MDD, joint_mdd_breaks
from gcbha.planner.world import AgentSpec, World
from gcbha.scenarios.grid import GridMap

DATA = Path(__file__).parent / "data" / "movingai"
MICRO = {r["instance"]: r for r in csv.DictReader(open(DATA / "micro" / "expected_soc.csv"))}


def load(name: str) -> tuple[World, list[AgentSpec]]:
    world = World(GridMap.read_movingai(DATA / "micro" / f"{name}.map"))
    specs = []
    lines = (DATA / "micro" / f"{name}.scen").read_text().splitlines()[1:]
    for i, line in enumerate(lines[:int(MICRO[name]["agents"])]):
        f = line.split("\t")
        sx, sy, gx, gy = map(int, f[4:8])
        specs.append(AgentSpec(i, world.flat((sx, sy)), 1, 1, (world.flat((gx, gy)),)))
    return world, specs


def full_walk_breaks(m1: MDD, m2: MDD, nbrs) -> bool:
    """The joint MDD walked over every tick (the computation the windowed walk shortens)."""
    t0, T = max(m1.start_t, m2.start_t), max(m1.cost, m2.cost)

    def level(m, t):
        return m.anchors.get(m.cost if t >= m.cost else t, ())

    cur = {(a, b) for a in level(m1, t0) for b in level(m2, t0) if a != b}
    for t in range(t0, T):
        n1, n2 = level(m1, t + 1), level(m2, t + 1)
        cur = {(a2, b2) for a, b in cur for a2 in nbrs[a] + (a,) if a2 in n1
               for b2 in nbrs[b] + (b,) if b2 in n2 and a2 != b2 and not (a2 == b and b2 == a)}
        if not cur:
            return True
    return not cur


def paths_of(m: MDD, nbrs) -> list[list[int]]:
    """Every path through a (small) unit MDD, consecutive levels linked when adjacent."""
    out = [[a] for a in m.anchors.get(m.start_t, ())]
    for t in range(m.start_t + 1, m.cost + 1):
        nxt = m.anchors.get(t, set())
        out = [p + [b] for p in out for b in nbrs[p[-1]] + (p[-1],) if b in nxt]
    return out


def random_mdds(seed: int, world: World, specs: list[AgentSpec], count: int):
    """MDDs of the micro agents under a few random vertex constraints, at their optimal cost."""
    rng = random.Random(seed)
    free = [c for c in range(world.NC) if world.fits(1)[c]]
    out = []
    for _ in range(count):
        k = rng.randrange(len(specs))
        ticks = [rng.randrange(1, 8) for _ in range(rng.randrange(3))]
        cons = tuple(Area(k, (rng.choice(free),), t, t) for t in ticks)
        table = ConstraintTable(world, 1, cons)
        p = search(world, specs[k], table)
        if p is not None:
            out.append(MDD(world, specs[k], table, p.end))
    return out


@pytest.mark.parametrize("name", ["rand8x8_s1", "rand8x8_s5", "mapf_simple1", "mapf_swap2"])
def test_windowed_joint_mdd_walk_agrees_with_the_full_walk(name):
    world, specs = load(name)
    nbrs = world.neighbours(1)
    mdds = random_mdds(7, world, specs, 12)
    pairs = 0
    for m1, m2 in itertools.combinations(mdds, 2):
        if m1.anchors.get(m1.start_t) == m2.anchors.get(m2.start_t):
            continue  # one agent twice
        assert joint_mdd_breaks(m1, m2, nbrs) == full_walk_breaks(m1, m2, nbrs)
        pairs += 1
    assert pairs > 10


@pytest.mark.parametrize("name", ["rand8x8_s1", "rand8x8_s8", "mapf_simple1"])
def test_goal_cover_from_a_tick_matches_the_paths(name):
    world, specs = load(name)
    nbrs = world.neighbours(1)
    checked = 0
    for m in random_mdds(3, world, specs, 10):
        ps = paths_of(m, nbrs)
        if not ps or len(ps) > 5000:
            continue
        for cell in {c for lvl in m.anchors.values() for c in lvl}:
            for t in range(m.start_t, m.cost + 2):
                every = all(any(p[min(tt, m.cost) - m.start_t] == cell
                                for tt in range(t, max(t, m.cost) + 1)) for p in ps)
                assert m.covers_from(t, cell, nbrs) == every, (cell, t)
                checked += 1
    assert checked > 50


def test_flood_cap_keeps_the_cost_and_the_conflict_preference_when_uncapped():
    world, specs = load("rand8x8_s5")
    others = [search(world, s, ConstraintTable(world, 1)) for s in specs[1:]]
    cat = CAT.of(others)
    table = ConstraintTable(world, 1, (Area(0, (specs[0].goals[0],), 0, 3),))
    costs = {cap: search(world, specs[0], table, cat, tie_cap=cap).cost
             for cap in (0, 1, 5, 10 ** 9)}
    assert len(set(costs.values())) == 1


@pytest.mark.parametrize("name", ["rand8x8_s1", "rand8x8_s5", "rand8x8_s8"])
def test_memo_shared_with_pair_searches_keeps_the_optimum_and_searches_each_set_once(name):
    world, specs = load(name)
    opt = int(MICRO[name]["optimal_soc"])
    for reuse in (True, False):
        s = cbs.CBS(world, specs, None, replace(cbs.DSFC, reuse=reuse,
                                                deadline=time.perf_counter() + 60))
        r = s.solve()
        assert (r.status, r.cost) == ("optimal", opt)
        if reuse:  # pair searches included: one low-level search per (agent, constraint set)
            assert r.ll.calls == len(s.memo.planned) > len(specs)
        else:
            assert not s.memo.planned


def holds_the_focal_bound(options, names) -> None:
    """Each micro instance: bounded, lower bound <= optimum <= cost <= 1.2 x lower bound."""
    for name in names:
        world, specs = load(name)
        opt = int(MICRO[name]["optimal_soc"])
        r = cbs.solve(world, specs, None, replace(options, deadline=time.perf_counter() + 60))
        assert r.status == "bounded"
        assert r.lower_bound <= opt <= r.cost <= 1.2 * r.lower_bound


@pytest.mark.parametrize("ll_w", [1.0, 1.1])
def test_focal_with_its_own_low_level_bound_holds_the_bound(ll_w):
    holds_the_focal_bound(replace(cbs.focal(1.2), ll_w=ll_w), ("rand8x8_s1", "rand8x8_s5"))


def test_target_split_keeps_every_later_visitor_off_the_goal():
    # agent 0 parks at the corridor's middle early; agents 1 and 2 both pass through it later
    grid = GridMap.from_rows(["@@@@@@@@@", ".........", "@@@@.@@@@"])
    world = World(grid)
    f = world.flat
    specs = [AgentSpec(0, f((4, 2)), 1, 1, (f((4, 1)),)),
             AgentSpec(1, f((1, 1)), 1, 1, (f((8, 1)),)),
             AgentSpec(2, f((0, 1)), 1, 1, (f((7, 1)),))]
    s = cbs.CBS(world, specs)
    paths = [search(world, sp, ConstraintTable(world, 1)) for sp in specs]
    from gcbha.planner.conflicts import all_conflicts
    node = s.node(paths, [()] * 3, [0] * 3, all_conflicts(paths), 0)
    c = next(cs[0] for pair, cs in node.conflicts.items() if pair == (0, 1))
    tc = s.target_conflict(node, c)
    assert tc is not None and tc.kind == "target"
    settle, off = s.target_branches(node, tc)
    assert set(settle) == {0} and set(off) == {1, 2}
    assert all(a.cells == (f((4, 1)),) and a.t1 == cbs.FOREVER for cs in off.values()
               for a in cs)


def face_to_face() -> tuple[World, list[AgentSpec]]:
    """Two agents start facing each other inside a 1-wide corridor (row 2, x 1..9, between
    junctions at x 0 and 10; rows 0 and 4 go around): one must back out of its end."""
    grid = GridMap.from_rows(["...........",
                              ".@@@@@@@@@.",
                              "...........",
                              ".@@@@@@@@@.",
                              "..........."])
    world = World(grid)
    f = world.flat
    return world, [AgentSpec(0, f((6, 2)), 1, 1, (f((0, 2)),)),
                   AgentSpec(1, f((5, 2)), 1, 1, (f((10, 2)),))]


def test_corridor_split_counts_the_whole_corridor_when_an_agent_starts_inside():
    from gcbha.planner.conflicts import all_conflicts
    from gcbha.planner.corridor import find_corridor
    world, specs = face_to_face()
    paths = [search(world, sp, ConstraintTable(world, 1)) for sp in specs]
    cs = all_conflicts(paths)[(0, 1)]
    ranges = {}
    for full in (False, True):
        cor = find_corridor(world, cs[0], specs, paths, [(), ()], full_length=full)
        assert cor is not None and cor.kind == "corridor"
        ranges[full] = sorted(c.t1 for c in cor.c1 + cor.c2)
    # agent 0 reaches x 0 at 6, agent 1 reaches x 10 at 5; each range is the other's time + k:
    # k is the whole corridor between the junctions (10), not the 6 cells ahead of agent 0
    assert ranges == {False: [5 + 6, 6 + 6], True: [5 + 10, 6 + 10]}


@pytest.mark.parametrize("name", ["rand8x8_s1", "rand8x8_s5", "mapf_simple1", "mapf_swap2"])
def test_whole_corridor_split_and_newest_first_ties_keep_the_optimum(name):
    world, specs = load(name)
    opt = int(MICRO[name]["optimal_soc"])
    for full, lifo in ((True, True), (False, True), (True, False)):
        r = cbs.solve(world, specs, None, replace(cbs.DSFC, corridor_full=full, lifo=lifo,
                                                  deadline=time.perf_counter() + 60))
        assert (r.status, r.cost) == ("optimal", opt)


def test_whole_corridor_split_on_agents_starting_face_to_face():
    world, specs = face_to_face()
    costs, nodes = {}, {}
    for full in (True, False):
        r = cbs.solve(world, specs, None, replace(cbs.DSFC, corridor_full=full))
        costs[full], nodes[full] = r.cost, r.expanded
    assert costs[True] == costs[False]
    assert nodes[True] <= nodes[False]


@pytest.mark.parametrize("lifo", [True, False])
def test_focal_depth_first_ties_hold_the_bound(lifo):
    holds_the_focal_bound(replace(cbs.focal(1.2), focal_lifo=lifo),
                          ("rand8x8_s1", "rand8x8_s5", "rand10x10_s15"))


def test_focal_low_level_past_its_cap_still_holds_the_bound():
    """Past the cap the focal low level orders by f: the path it returns still costs at most
    w times its lower bound, and that bound stays below the optimum."""
    world, specs = load("rand8x8_s5")
    others = [search(world, s, ConstraintTable(world, 1)) for s in specs[1:]]
    cat = CAT.of(others)
    table = ConstraintTable(world, 1, (Area(0, (specs[0].goals[0],), 0, 6),))
    best = search(world, specs[0], table).cost
    for cap in (0, 5, 10 ** 9):
        p = search(world, specs[0], table, cat, w=1.5, focal_cap=cap)
        assert p.lb <= best <= p.cost <= 1.5 * p.lb
    # and on whole instances
    for cap in (0, 20):
        r = cbs.solve(world, specs, None, replace(cbs.focal(1.2), ll_focal_cap=cap,
                                                  deadline=time.perf_counter() + 60))
        opt = int(MICRO["rand8x8_s5"]["optimal_soc"])
        assert r.status == "bounded" and r.lower_bound <= opt <= r.cost <= 1.2 * r.lower_bound
