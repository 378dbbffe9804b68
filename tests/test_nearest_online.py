"""The centralised online baseline (agents/allocators/nearest_online.py): oldest order first,
nearest free robot, nothing known before its release, and what nobody can serve dropped."""
from __future__ import annotations

import numpy as np

from gcbha.agents.allocators.nearest_online import dispatch
from gcbha.agents.allocators.baseline_common import real_tasks, serve_alone
from gcbha.planner.distance import make_estimator
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import SPECIAL, Agent, Instance, Params, Task

CORRIDOR = GridMap.from_rows(["." * 30])  # one row: a distance is a difference of x


def corridor(agents: list[Agent], tasks: list[Task]) -> Instance:
    return Instance(grid=CORRIDOR, agents=agents, tasks=tasks, params=Params(capacity=False))


def task(i: int, pick: int, drop: int, release: float, due: float = 1000.0,
         cargo: str = "general") -> Task:
    return Task(i, (pick, 0), (drop, 0), release, due, 10.0, cargo, 100.0)


def exact(inst: Instance):
    return make_estimator("exact", inst.grid, inst.layout)


def test_the_nearest_free_robot_takes_the_oldest_order():
    inst = corridor([Agent(0, (0, 0)), Agent(1, (20, 0))],
                    [task(0, 18, 25, 0.0), task(1, 2, 5, 0.0)])
    out = dispatch(inst, exact(inst))
    # order 0 is the oldest (equal release, lower id): robot 1 is nearest its pickup
    assert [a.task.id for a in out.assignments[1]] == [0]
    assert [a.task.id for a in out.assignments[0]] == [1]
    a = out.assignments[1][0]
    assert (a.at, a.t_pick, a.t_drop) == (0.0, 2.0, 9.0)
    assert not out.dropped


def test_oldest_first_even_when_a_newer_order_is_nearer():
    # one robot at 10; order 0 (released at 0, far) comes before order 1 (released at 1, near)
    inst = corridor([Agent(0, (10, 0))], [task(0, 0, 1, 0.0), task(1, 11, 12, 1.0)])
    out = dispatch(inst, exact(inst))
    assert [a.task.id for a in out.assignments[0]] == [0, 1]
    first, second = out.assignments[0]
    # the second is assigned when the robot is free again, and served from where it stood
    assert second.at == first.t_drop == 11.0
    assert second.t_pick == first.t_drop + 10.0


def test_nothing_is_assigned_before_its_release():
    inst = corridor([Agent(0, (0, 0))], [task(0, 5, 6, 40.0)])
    out = dispatch(inst, exact(inst))
    (a,) = out.assignments[0]
    assert a.at == 40.0 and a.t_pick == 45.0


def test_a_busy_robot_takes_the_order_it_can_still_serve_once_free():
    inst = corridor([Agent(0, (0, 0))], [task(0, 0, 10, 0.0), task(1, 12, 14, 1.0, due=30.0)])
    out = dispatch(inst, exact(inst))
    assert [a.task.id for a in out.assignments[0]] == [0, 1]
    assert out.assignments[0][1].at == 10.0


def test_an_order_nobody_can_serve_on_time_is_dropped_and_does_not_block_the_next():
    inst = corridor([Agent(0, (0, 0))],
                    [task(0, 29, 28, 0.0, due=10.0), task(1, 3, 4, 0.0, due=50.0)])
    out = dispatch(inst, exact(inst))
    assert [t.id for t in out.dropped] == [0]
    assert [a.task.id for a in out.assignments[0]] == [1]


def test_cargo_decides_who_may_take_it():
    inst = corridor([Agent(0, (5, 0)), Agent(1, (25, 0), cargo=("general", SPECIAL))],
                    [task(0, 6, 7, 0.0, cargo=SPECIAL)])
    out = dispatch(inst, exact(inst))
    assert [a.task.id for a in out.assignments[1]] == [0] and not out.assignments[0]


def test_on_a_generated_warehouse_every_piece_once_on_time_and_after_its_release():
    inst = generate_instance(np.random.default_rng(3), 6, 30)
    d = exact(inst)
    out = dispatch(inst, d)
    seen = [a.task.id for asg in out.assignments.values() for a in asg]
    assert len(seen) == len(set(seen))
    assert len(seen) + len(out.dropped) == len(real_tasks(inst))
    for rid, asg in out.assignments.items():
        agent = inst.agent(rid)
        pos, free = agent.pos, 0.0
        for a in asg:
            assert a.at >= a.task.t_start and a.at >= free
            served = serve_alone(agent, pos, a.at, a.task, d)
            assert served is not None and (served.t_pick, served.t_drop) == (a.t_pick, a.t_drop)
            assert a.t_drop <= a.task.t_end
            pos, free = a.task.delivery, a.t_drop
        route = out.route(rid)
        assert [p.kind for p in route] == ["pickup", "delivery"] * len(asg)

