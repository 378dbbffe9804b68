"""The baselines (nCAR, CENTRAL, TA-priority, optimal, CBGA after Hunt et al.) on small seeded
instances: valid allocations, the optimum as a ceiling, CENTRAL's matching, clear refusals."""
from __future__ import annotations

import itertools
import math
from collections import defaultdict
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcbha.agents.allocation import Allocation, retime, route_value
from gcbha.agents.allocators import AllocConfig, allocate, cbga_groups, central
from gcbha.agents.allocators.baseline_common import effective, real_tasks, serve_alone
from gcbha.agents.score import eq9
from gcbha.agents.validate import check_allocation
from gcbha.planner.distance import make_estimator
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import Agent, Instance, Params, Task
from gcbha.scenarios.warehouse import Layout, warehouse

TINY_LAYOUT = Layout(x0=3, y0=2, l=4, w=6, h=4, thickness=1, columns=2, rows=2, width=16,
                     height=9)  # the 16×9 warehouse of conftest.py
BASELINES = ("ncar", "central", "ta-priority", "cbga-hunt")


def run(algorithm: str, instance: Instance, **kw) -> Allocation:
    config = AllocConfig(algorithm=algorithm, **kw)
    if algorithm == "cbga-hunt":  # not registered in ALGORITHMS yet
        return cbga_groups.allocate(instance, config)
    return allocate(instance, config)


def make(seed: int, agents: int, tasks: int, capacity: bool = True) -> Instance:
    return generate_instance(np.random.default_rng(seed), agents, tasks, capacity=capacity)


def assert_valid(instance: Instance, alloc: Allocation, one_trip: bool = False) -> None:
    """Every property the brief names, checked here independently of the allocators."""
    d = make_estimator(alloc.estimator, instance.grid, instance.layout)
    cap, lam = instance.params.capacity, instance.params.lam
    parents = {t.id: t for t in instance.tasks}
    seen: set[int] = set()
    per_parent: dict[int, float] = defaultdict(float)
    for ar in alloc.agents:
        agent = instance.agent(ar.id)
        for t in ar.tasks:
            assert t.id not in seen, f"task {t.id} assigned twice"
            seen.add(t.id)
            assert agent.carries(t.cargo), f"agent {agent.id} cannot carry task {t.id}"
            per_parent[t.root] += t.request
        kinds: dict[int, list[str]] = defaultdict(list)
        load, pick = 0.0, {}
        for p in ar.route:
            kinds[p.task.id].append(p.kind)
            if p.kind == "pickup":
                assert p.eta >= p.task.t_start - 1e-9
                load += p.task.request
                pick[p.task.id] = p.eta
                if cap:
                    assert load <= agent.capacity + 1e-9, f"agent {agent.id} overloaded"
            else:
                assert p.eta <= p.task.t_end + 1e-9, f"task {p.task.id} delivered late"
                assert pick[p.task.id] < p.eta
                load -= p.task.request
        assert all(k == ["pickup", "delivery"] for k in kinds.values())
        assert set(kinds) == {t.id for t in ar.tasks}
        if one_trip and cap:
            assert sum(t.request for t in ar.tasks) <= agent.capacity + 1e-9
        retimed = retime(agent, [(p.task, p.kind) for p in ar.route], d, cap) or []
        assert [p.eta for p in retimed] == pytest.approx([p.eta for p in ar.route], abs=1e-9)
        score = sum(eq9(p.task, pick[p.task.id], p.eta, lam)
                    for p in ar.route if p.kind == "delivery")
        assert ar.score == pytest.approx(score, rel=1e-9, abs=1e-9)
    unassigned = dict(alloc.unassigned)
    for j, t in parents.items():
        assert per_parent.get(j, 0.0) <= t.request + 1e-6
        if per_parent.get(j, 0.0) < t.request - 1e-6:
            assert unassigned.get(j), f"task {j} neither assigned nor reported"
    assert check_allocation(instance, alloc.to_dict()) == []


@pytest.mark.parametrize("algorithm", BASELINES)
@pytest.mark.parametrize("seed,agents,tasks,capacity",
                         [(0, 5, 15, True), (1, 8, 25, True), (2, 5, 15, False)])
def test_baseline_gives_a_valid_allocation(algorithm, seed, agents, tasks, capacity):
    instance = make(seed, agents, tasks, capacity)
    alloc = run(algorithm, instance)
    assert_valid(instance, alloc)
    assert alloc.algorithm == algorithm
    assert alloc.total_score > 0
    assert {"rounds", "messages"} <= set(alloc.stats)


@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), agents=st.integers(1, 6), tasks=st.integers(0, 18),
       capacity=st.booleans(), max_trips=st.sampled_from([None, 1, 2]))
def test_baselines_stay_valid_on_random_instances(seed, agents, tasks, capacity, max_trips):
    instance = make(seed, agents, tasks, capacity)
    for algorithm in BASELINES:
        alloc = run(algorithm, instance, max_trips=max_trips)
        assert_valid(instance, alloc, one_trip=max_trips == 1)


@pytest.mark.parametrize("algorithm", BASELINES)
def test_baseline_is_deterministic(algorithm):
    instance = make(3, 4, 10)
    a, b = run(algorithm, instance), run(algorithm, instance)
    assert [[(p.task.id, p.kind) for p in r.route] for r in a.agents] == \
        [[(p.task.id, p.kind) for p in r.route] for r in b.agents]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_optimal_is_a_ceiling_for_one_trip(seed):
    instance = make(seed, 3, 5)
    best = run("optimal", instance)
    assert_valid(instance, best, one_trip=True)
    assert best.stats["proven_optimal"]
    assert best.stats["lp_bound"] >= best.total_score - 1e-6
    # cbga-hunt is left out: it splits large tasks into equal shares, not Alg. 2's pieces,
    # so it solves a different problem the optimum does not bound
    for algorithm in ("ncar", "central", "ta-priority", "gcbha", "cbga", "cbba"):
        other = run(algorithm, instance, estimator="eq8", max_trips=1)
        assert_valid(instance, other, one_trip=True)
        assert best.total_score >= other.total_score - 1e-6, algorithm


def _best_one_trip_by_brute_force(instance: Instance, estimator: str) -> float:
    """Every split of the tasks among the agents, every order with pickups before deliveries."""
    d = make_estimator(estimator, instance.grid, instance.layout)
    cap, lam = instance.params.capacity, instance.params.lam
    tasks = real_tasks(instance)

    def best_route(agent, bundle) -> float | None:
        if not all(agent.carries(t.cargo) for t in bundle):
            return None
        if cap and sum(t.request for t in bundle) > agent.capacity:
            return None
        if not bundle:
            return 0.0
        points = [(t, k) for t in bundle for k in ("pickup", "delivery")]
        best = None
        for order in itertools.permutations(points):
            if any(order.index((t, "pickup")) > n for n, (t, k) in enumerate(order)
                   if k == "delivery"):
                continue
            route = retime(agent, list(order), d, cap)
            if route is not None:
                v = route_value(route, lam)
                best = v if best is None else max(best, v)
        return best

    best = 0.0
    for owner in itertools.product(range(-1, len(instance.agents)), repeat=len(tasks)):
        total = 0.0
        for i, agent in enumerate(instance.agents):
            v = best_route(agent, [t for t, o in zip(tasks, owner) if o == i])
            if v is None:
                break
            total += v
        else:
            best = max(best, total)
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_optimal_matches_exhaustive_search(seed):
    instance = make(seed, 2, 3)
    alloc = run("optimal", instance, estimator="manhattan")
    assert alloc.total_score == pytest.approx(
        _best_one_trip_by_brute_force(instance, "manhattan"), rel=1e-9)


def test_optimal_interleaves_when_it_pays():
    """Two pickups side by side, deliveries side by side: both pickups first is best."""
    grid, layout = warehouse(TINY_LAYOUT)
    instance = Instance(grid, [Agent(0, (0, 0))],
                        [Task(0, (3, 1), (14, 1), 0.0, 100.0, 20.0, value=200.0),
                         Task(1, (4, 1), (14, 3), 0.0, 100.0, 20.0, value=200.0)],
                        Params(), layout)
    alloc = run("optimal", instance, estimator="manhattan")
    assert_valid(instance, alloc, one_trip=True)
    assert [p.kind for p in alloc.agents[0].route] == ["pickup", "pickup", "delivery", "delivery"]
    assert alloc.total_score == pytest.approx(
        _best_one_trip_by_brute_force(instance, "manhattan"), rel=1e-9)


def test_optimal_refuses_a_big_instance_in_one_line():
    with pytest.raises(ValueError, match=r"^optimal: instance too large") as info:
        run("optimal", make(0, 10, 40))
    assert "\n" not in str(info.value)


def _first_round_brute_force(instance: Instance) -> tuple[int, float]:
    """(pairs, total distance) of the best matching of all agents at time 0: as many feasible
    pairs as possible, then the least total distance, by trying every assignment."""
    d = make_estimator("exact", instance.grid, instance.layout)
    tasks = instance.tasks
    fleet = [effective(a, instance.params.capacity) for a in instance.agents]
    best = (0, 0.0)
    for choice in itertools.product(range(-1, len(tasks)), repeat=len(fleet)):
        used = [c for c in choice if c >= 0]
        if len(used) != len(set(used)):
            continue
        pairs, cost = 0, 0.0
        for a, c in zip(fleet, choice):
            if c < 0:
                continue
            t = tasks[c]
            if not a.carries(t.cargo) or t.request > a.capacity:
                break
            if serve_alone(a, a.pos, 0.0, t, d) is None:
                break
            pairs += 1
            cost += d(a.pos, t.pickup, a.size)
        else:
            if pairs > best[0] or (pairs == best[0] and cost < best[1] - 1e-9):
                best = (pairs, cost)
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_central_first_round_is_a_minimum_cost_matching(seed):
    instance = make(seed, 3, 4)
    instance.tasks = instance.tasks[:4]
    assert all(t.request <= 100 for t in instance.tasks)  # no decomposition: ids are tasks
    alloc = run("central", instance)
    d = make_estimator("exact", instance.grid, instance.layout)
    first = alloc.stats["first_round"]
    cost = sum(d(instance.agent(a).pos, instance.task(j).pickup, instance.agent(a).size)
               for a, j in first)
    assert (len(first), cost) == pytest.approx(_first_round_brute_force(instance))


def test_central_matching_skips_infeasible_pairs():
    cost = np.array([[1.0, 5.0], [2.0, 9.0]])
    ok = np.array([[True, False], [True, False]])
    assert central.match(cost, ok) == [(0, 0)]
    ok = np.array([[True, True], [True, False]])
    assert sorted(central.match(cost, ok)) == [(0, 1), (1, 0)]  # both served beats cheaper one


def test_one_task_at_a_time_for_central_and_ta_priority():
    instance = make(4, 5, 15)
    for algorithm in ("central", "ta-priority"):
        for ar in run(algorithm, instance).agents:
            kinds = [p.kind for p in ar.route]
            assert kinds == ["pickup", "delivery"] * (len(kinds) // 2)


def test_max_trips_bounds_the_tasks_of_central_and_ta_priority():
    instance = make(5, 4, 12)
    for algorithm in ("central", "ta-priority"):
        alloc = run(algorithm, instance, max_trips=2)
        assert_valid(instance, alloc)
        assert all(len(ar.tasks) <= 2 for ar in alloc.agents)


def test_ta_priority_records_a_priority_order_by_completion():
    instance = make(6, 5, 15)
    alloc = run("ta-priority", instance)
    order = alloc.stats["priority_order"]
    assert sorted(order) == sorted(a.id for a in instance.agents)
    done = {ar.id: (ar.route[-1].eta if ar.route else 0.0) for ar in alloc.agents}
    assert [done[i] for i in order] == sorted(done.values(), reverse=True)
    assert alloc.stats["makespan"] == pytest.approx(max(done.values()))


def test_ta_priority_balances_the_makespan():
    """Two agents at opposite ends, two tasks at each end: each agent serves its own end."""
    grid, layout = warehouse(TINY_LAYOUT)
    agents = [Agent(0, (0, 0)), Agent(1, (15, 0))]
    tasks = [Task(0, (1, 1), (1, 8), 0.0, 500.0, 20.0, value=200.0),
             Task(1, (1, 3), (1, 7), 0.0, 500.0, 20.0, value=200.0),
             Task(2, (14, 1), (14, 8), 0.0, 500.0, 20.0, value=200.0),
             Task(3, (14, 3), (14, 7), 0.0, 500.0, 20.0, value=200.0)]
    instance = Instance(grid, agents, tasks, Params(), layout)
    alloc = run("ta-priority", instance)
    assert_valid(instance, alloc)
    assert {t.id for t in alloc.route_of(0).tasks} == {0, 1}
    assert {t.id for t in alloc.route_of(1).tasks} == {2, 3}


def test_ncar_keeps_special_cargo_on_its_carriers_and_clusters_within_bounds():
    instance = make(8, 10, 40)
    alloc = run("ncar", instance)
    assert_valid(instance, alloc)
    bounds = alloc.stats["cluster_bounds"]
    assert bounds == {"general": 100.0, "special": 200.0}
    for ar in alloc.agents:  # a trip: pickups, then deliveries, until the robot is empty
        load = peak = 0.0
        for p in ar.route:
            load += p.task.request if p.kind == "pickup" else -p.task.request
            peak = max(peak, load)
            if abs(load) < 1e-9:
                peak = 0.0
            assert peak <= bounds[p.task.cargo] + 1e-9


def test_cbga_hunt_gives_large_tasks_several_winners():
    instance = make(9, 10, 20)
    large = [t for t in instance.tasks if t.request > 200]
    assert large
    alloc = run("cbga-hunt", instance)
    assert_valid(instance, alloc)
    holders: dict[int, set[int]] = defaultdict(set)
    for ar in alloc.agents:
        for t in ar.tasks:
            holders[t.root].add(ar.id)
    multi = [t for t in large if len(holders.get(t.id, ())) > 1]
    assert multi, "no large task was shared by several agents"
    for t in multi:  # equal shares, one per winner
        shares = [p.request for ar in alloc.agents for p in ar.tasks if p.root == t.id]
        assert len(shares) == len(holders[t.id])
        assert max(shares) == pytest.approx(min(shares))
    assert alloc.stats["messages"] > 0 and alloc.stats["rounds"] > 0


@pytest.mark.parametrize("topology", ["ring", "line"])
def test_cbga_hunt_converges_on_sparse_graphs(topology):
    instance = make(10, 6, 12)
    alloc = run("cbga-hunt", instance, topology=topology)
    assert_valid(instance, alloc)
    assert alloc.stats["converged"]


@pytest.mark.parametrize("algorithm", BASELINES)
def test_unassigned_tasks_have_reasons(algorithm):
    instance = make(11, 3, 10)
    t0, t1 = instance.tasks[0], instance.tasks[1]
    instance.tasks[0] = replace(t0, cargo="frozen")  # nobody carries it
    instance.tasks[1] = replace(t1, t_end=t1.t_start)  # cannot be delivered in time
    alloc = run(algorithm, instance)
    assert_valid(instance, alloc)
    reasons = dict(alloc.unassigned)
    assert "no agent carries cargo 'frozen'" in reasons[t0.id]
    assert reasons[t1.id]
    assert all(isinstance(r, str) and r for r in reasons.values())
    assert math.isclose(alloc.to_dict()["stats"]["total_score"], alloc.total_score)
