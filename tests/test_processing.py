"""Properties of decomposition (Alg. 2), grouping (Alg. 3), sorting (Alg. 5) and Eq. 8."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcbha.agents.score import Scorer, Stop, eq9
from gcbha.agents.tasks import decompose, group, route_times, unpack_and_sort
from gcbha.planner.distance import Euclid, Exact, Manhattan, ShelfAware, distance_matrix
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.warehouse import warehouse

GRID, LAYOUT = warehouse()
EXACT = Exact(GRID)
EQ8 = ShelfAware(LAYOUT)
FREE = GRID.free_cells()

seeds = st.integers(0, 2**31)


@settings(max_examples=25, deadline=None)
@given(seed=seeds, n_tasks=st.integers(1, 40), n_agents=st.integers(2, 12))
def test_decomposition_conserves_requests(seed, n_tasks, n_agents):
    inst = generate_instance(np.random.default_rng(seed), n_agents, n_tasks)
    pieces = decompose(inst.tasks, inst.agents)
    smallest = min(a.capacity for a in inst.agents)
    largest = max(a.capacity for a in inst.agents)
    for t in inst.tasks:
        mine = [p for p in pieces if p.root == t.id]
        assert math.isclose(sum(p.request for p in mine), t.request)
        assert math.isclose(sum(p.value for p in mine), t.value)
        if t.request > largest:
            assert all(p.request <= smallest for p in mine) and len(mine) > 1
        else:
            assert mine == [t]
    assert len({p.id for p in pieces}) == len(pieces)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, n_tasks=st.integers(1, 30), r=st.sampled_from([50.0, 100.0]))
def test_grouping_partitions_within_request_and_cargo(seed, n_tasks, r):
    inst = generate_instance(np.random.default_rng(seed), 6, n_tasks)
    real = decompose(inst.tasks, inst.agents)
    groups = group(real, r, EQ8, GRID).groups
    members = [m.id for g in groups for m in g.real_tasks()]
    assert sorted(members) == sorted(t.id for t in real)  # a partition
    for g in groups:
        ms = g.real_tasks()
        assert len({m.cargo for m in ms}) == 1
        if len(ms) > 1:
            assert g.request <= r
            assert g.t_start == min(m.t_start for m in ms)
            assert g.t_end == min(m.t_end for m in ms)
            assert GRID.is_free(g.pickup) and GRID.is_free(g.delivery)


@settings(max_examples=20, deadline=None)
@given(seed=seeds, k=st.integers(1, 5))
def test_sorted_route_keeps_pickups_before_deliveries(seed, k):
    inst = generate_instance(np.random.default_rng(seed), 3, 12, capacity=False)
    agent = inst.agents[0]
    tasks = [t for t in inst.tasks if agent.carries(t.cargo)][:k]
    route, dropped = unpack_and_sort(tasks, agent, agent.pos, 0.0, EQ8, 0.1, capacity=False)
    seen = set()
    for p in route:
        if p.kind == "pickup":
            seen.add(p.task.id)
        else:
            assert p.task.id in seen
            assert p.eta <= p.task.t_end + 1e-9
    assert {p.task.id for p in route} | {t.id for t in dropped} == {t.id for t in tasks}
    unbounded = replace(agent, capacity=math.inf)  # capacities are ignored in this mode
    times = route_times([(p.task, p.kind) for p in route], unbounded, agent.pos, 0.0, EQ8)
    assert times == [p.eta for p in route] or not route


@settings(max_examples=200, deadline=None)
@given(i=st.integers(0, len(FREE) - 1), j=st.integers(0, len(FREE) - 1))
def test_eq8_bounds(i, j):
    a, b = FREE[i], FREE[j]
    assert EQ8(a, b) >= Manhattan()(a, b)
    if _straight_path(a, b):
        assert EQ8(a, b) == EXACT(a, b)


def _straight_path(a, b) -> bool:
    """An L-shaped path of free cells joins a and b (a rectangular path exists)."""
    def free_line(p, q):
        (x0, y0), (x1, y1) = p, q
        if x0 == x1:
            return all(GRID.is_free((x0, y)) for y in range(min(y0, y1), max(y0, y1) + 1))
        return all(GRID.is_free((x, y0)) for x in range(min(x0, x1), max(x0, x1) + 1))
    corner1, corner2 = (b[0], a[1]), (a[0], b[1])
    return (free_line(a, corner1) and free_line(corner1, b)) or \
        (free_line(a, corner2) and free_line(corner2, b))


@settings(max_examples=20, deadline=None)
@given(seed=seeds, transpose=st.booleans())
def test_distance_matrix_equals_pairwise(seed, transpose):
    """The vectorised all-pairs matrices used by grouping give the scalar estimators' values
    (cells anywhere on the map: shelves, aisles, strips)."""
    rng = np.random.default_rng(seed)
    cells = [(int(x), int(y)) for x, y in rng.integers(0, 80, size=(40, 2))]
    for est in (ShelfAware(LAYOUT, transpose), Manhattan(), Euclid()):
        m = distance_matrix(est, cells[:25], cells[10:])
        ref = np.array([[est(a, b) for b in cells[10:]] for a in cells[:25]])
        assert m.shape == (25, 30)
        np.testing.assert_allclose(m, ref, rtol=0, atol=1e-9)


def test_eq9_and_marginal_gain():
    inst = generate_instance(np.random.default_rng(4), 2, 6, capacity=False)
    agent = inst.agents[0]
    sc = Scorer(agent, EQ8, 0.1)
    t = next(t for t in inst.tasks if agent.carries(t.cargo))
    served = sc.serve(t, Stop(agent.pos, 0.0))
    if served is not None:
        gain, stop = served
        t_pick = max(t.t_start, EQ8(agent.pos, t.pickup) / agent.speed)
        assert math.isclose(gain, eq9(t, t_pick, stop.time, 0.1))
        found = sc.best_insertion([], Stop(agent.pos, 0.0), t, 0.0)
        assert found is not None and math.isclose(found[0], gain)
