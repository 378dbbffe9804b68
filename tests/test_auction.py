"""The auction's guarantees: it converges (exact ties, bid warping), routes run over several
trips within the capacity of each, targets are reachable, and reasons are true."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.agents.allocators.reasons import INFEASIBLE, alone_on_time
from gcbha.agents.core import AuctionCore
from gcbha.agents.evaluate import evaluate
from gcbha.agents.reach import Reach
from gcbha.agents.runner import make_topology, run_rounds
from gcbha.agents.score import Scorer, Stop
from gcbha.agents.validate import check_allocation
from gcbha.planner.distance import make_estimator
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent, Instance, Params, Task


@pytest.mark.parametrize("tasks,agents,seed,group_bid", [(50, 20, 0, None), (50, 20, 2, None),
                                                         (100, 20, 4, "route")])
@pytest.mark.parametrize("trips", ["one", "multi"])
def test_the_cycles_of_issue_14_converge(tasks, agents, seed, group_bid, trips):
    """Without capacity these ran to max_rounds: bids tied in value differed in their last
    bits and the tie rule flipped every round (seeds 0, 2); a non-DMG cycle with route bids."""
    inst = generate_instance(np.random.default_rng(seed), agents, tasks, capacity=False)
    a = allocate(inst, AllocConfig("gcbha", seed=seed, group_bid=group_bid, trips=trips))
    assert a.stats["converged"] and a.stats["max_rounds_hit"] == 0
    assert a.stats["rounds"] < 200


def cores_for(inst: Instance, trips: str = "multi", group_bid: str = "carry"):
    d = make_estimator("eq8", inst.grid, inst.layout)
    fleet = [a.id for a in inst.agents]
    return [AuctionCore(a, Scorer(a, d, inst.params.lam, group_bid), Stop(a.pos, 0.0),
                        fleet=fleet, trips=trips) for a in inst.agents]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bids_are_warped_along_the_bundle(seed):
    inst = generate_instance(np.random.default_rng(seed), 6, 30)
    cores = cores_for(inst)
    for c in cores:
        c.add_items(inst.tasks)
    stats = run_rounds(cores, make_topology("full", {a.id: a.pos for a in inst.agents},
                                            np.random.default_rng(0)), 500)
    assert stats.converged
    for c in cores:
        bids = [c.bids[j][1] for j in c.bundle]
        assert bids == sorted(bids, reverse=True)
        assert all(b >= 1e-6 for b in bids)


def test_equal_true_values_are_equal_bids():
    """Two same-speed agents that both wait at the pickup score it bit for bit alike, whatever
    else is on their paths, so the lower id wins and nothing flips."""
    inst = generate_instance(np.random.default_rng(3), 2, 4, capacity=False)
    grid = inst.grid
    far = Task(100, (1, 1), (2, 1), t_start=400.0, t_end=480.0, request=10.0, value=100.0)
    early = inst.tasks[0]
    d = make_estimator("exact", grid)
    a0 = Agent(0, (0, 0))
    a1 = Agent(1, (0, 0))
    s0, s1 = Scorer(a0, d), Scorer(a1, d)
    g0 = s0.best_insertion([], Stop((0, 0), 0.0), far)
    g1 = s1.best_insertion([early], Stop((0, 0), 0.0), far)
    assert g0 is not None and g1 is not None
    assert g1[1] == 1 and g0[0] == g1[0]


def test_several_trips_win_an_order_after_the_first_delivery():
    """One agent, capacity 10, two orders of 10: the paper's one-trip bundle takes one and
    auctions the other again from where the trip ended, too late; multi-trip routes take both."""
    grid = GridMap(np.zeros((5, 20), dtype=bool))
    agent = Agent(0, (0, 2), capacity=10.0)
    a = Task(0, (2, 2), (6, 2), 0.0, 30.0, 10.0, value=100.0)
    b = Task(1, (7, 2), (12, 2), 0.0, 14.0, 10.0, value=100.0)
    inst = Instance(grid, [agent], [a, b], Params())
    multi = allocate(inst, AllocConfig("cbba", estimator="exact"))
    assert [p.task.id for p in multi.agents[0].route] == [0, 0, 1, 1]
    assert check_allocation(inst, multi.to_dict()) == []
    assert evaluate(inst, multi).orders_on_time == 2
    one = allocate(inst, AllocConfig("cbba", estimator="exact", trips="one", max_trips=1))
    assert len(one.agents[0].tasks) == 1


def test_a_leftover_is_served_by_handing_an_order_to_another_agent():
    """Agent 0 wins order p (it is nearest); order L then fits no route on time: agent 0
    cannot serve both windows, agent 1 is too far from L. Relocation has agent 0 hand p to
    agent 1, which still makes p's window, and take L: both served."""
    grid = GridMap(np.zeros((5, 20), dtype=bool))
    agents = [Agent(0, (0, 2), capacity=100.0), Agent(1, (19, 2), capacity=100.0)]
    p = Task(0, (8, 2), (10, 2), 8.0, 13.5, 10.0, value=100.0)
    left = Task(1, (2, 2), (4, 2), 6.0, 10.0, 10.0, value=100.0)
    inst = Instance(grid, agents, [p, left], Params())
    alloc = allocate(inst, AllocConfig("cbba", estimator="exact"))
    assert alloc.stats["relocated"] == 1 and not alloc.unassigned
    assert [t.id for t in alloc.agents[0].tasks] == [1]
    assert [t.id for t in alloc.agents[1].tasks] == [0]
    assert check_allocation(inst, alloc.to_dict()) == []
    assert evaluate(inst, alloc).orders_on_time == 2


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("algorithm", ["gcbha", "cbga"])
def test_multi_trip_routes_are_valid_and_keep_the_capacity_per_trip(seed, algorithm):
    inst = generate_instance(np.random.default_rng(seed), 6, 30)
    alloc = allocate(inst, AllocConfig(algorithm, seed=seed))
    assert check_allocation(inst, alloc.to_dict()) == []
    for share in alloc.agents:
        cap = inst.agent(share.id).capacity
        load = 0.0
        for p in share.route:
            load += p.task.request if p.kind == "pickup" else -p.task.request
            assert load <= cap + 1e-9
    if algorithm == "gcbha":  # scored on the route it runs: evaluated as predicted
        ev = evaluate(inst, alloc, make_estimator("eq8", inst.grid, inst.layout))
        assert ev.score == pytest.approx(alloc.total_score, rel=1e-9)


def test_one_trip_option_is_the_paper_bundle():
    inst = generate_instance(np.random.default_rng(1), 6, 30)
    alloc = allocate(inst, AllocConfig("gcbha", trips="one", max_trips=1))
    assert alloc.stats["group_bid"] == "virtual" and alloc.stats["trips_mode"] == "one"
    for share in alloc.agents:
        assert sum(t.request for t in share.tasks) <= inst.agent(share.id).capacity + 1e-9


def test_no_target_beyond_the_footprint():
    """A 2x2 agent is never sent to a cell only a 1x1 footprint reaches (a one-cell pocket)."""
    blocked = np.zeros((6, 12), dtype=bool)
    blocked[0:3, 5] = blocked[0:3, 7] = True  # a one-wide pocket at x = 6, y = 0..2
    grid = GridMap(blocked)
    big = Agent(0, (0, 3), capacity=100.0, size=2)
    pocket = Task(0, (6, 0), (0, 5), 0.0, 200.0, 10.0, value=100.0)
    open_ = Task(1, (2, 3), (9, 4), 0.0, 200.0, 10.0, value=100.0)
    inst = Instance(grid, [big], [pocket, open_], Params())
    reach = Reach(grid)
    assert not reach(big, pocket) and reach(big, open_)
    for algorithm in ("gcbha", "cbga", "cbba"):
        alloc = allocate(inst, AllocConfig(algorithm, estimator="euclid"))
        assert [t.id for t in alloc.agents[0].tasks] == [1]
        assert "footprint" in dict(alloc.unassigned)[0]


@pytest.mark.parametrize("algorithm", ["gcbha", "cbga", "central", "ta-priority", "ncar"])
def test_infeasible_only_when_no_agent_could_make_it(algorithm):
    inst = generate_instance(np.random.default_rng(1), 10, 40)
    d = make_estimator("exact", inst.grid, inst.layout)
    alloc = allocate(inst, AllocConfig(algorithm, seed=1))
    by_id = {t.id: t for t in inst.tasks}
    for j, reason in alloc.unassigned:
        able = [a for a in inst.agents if a.carries(by_id[j].cargo)
                and alone_on_time(a, replace(by_id[j], request=0.0), d)]
        if reason == INFEASIBLE:
            assert not able


def test_a_run_that_hits_max_rounds_says_so_and_exits_non_zero(tmp_path):
    from gcbha.scenarios.formats import save_instance

    inst = generate_instance(np.random.default_rng(2), 6, 20)
    save_instance(inst, tmp_path / "i.json")
    out = subprocess.run([sys.executable, "-m", "gcbha.main", "allocate", str(tmp_path / "i.json"),
                          "--max-rounds", "1", "--quiet"], capture_output=True, text=True)
    assert out.returncode == 3
    assert "did not converge" in out.stderr

