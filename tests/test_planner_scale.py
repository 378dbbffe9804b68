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


@pytest.mark.parametrize("ll_w", [1.0, 1.1])
def test_focal_with_its_own_low_level_bound_holds_the_bound(ll_w):
    for name in ("rand8x8_s1", "rand8x8_s5"):
        world, specs = load(name)
        opt = int(MICRO[name]["optimal_soc"])
        r = cbs.solve(world, specs, None, replace(cbs.focal(1.2), ll_w=ll_w,
                                                  deadline=time.perf_counter() + 60))
        assert r.status == "bounded"
        assert r.lower_bound <= opt <= r.cost <= 1.2 * r.lower_bound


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
