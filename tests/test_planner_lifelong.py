"""Lifelong planning on the paper's 80×80 warehouse: every agent through its ordered targets."""
from __future__ import annotations

import numpy as np

from gcbha.planner.api import Budget, plan
from gcbha.planner.validate import validate
from gcbha.scenarios.generate import generate_instance


def nearest_task_targets(instance) -> dict[int, list[tuple[int, int]]]:
    """A simple assignment: the agent free earliest takes the nearest open task it can carry."""
    def man(a, b):
        return abs(a[0] - b[0]) + abs(a[1] - b[1])
    targets = {a.id: [] for a in instance.agents}
    pos = {a.id: a.pos for a in instance.agents}
    free_at = {a.id: 0.0 for a in instance.agents}
    open_tasks = list(instance.tasks)
    while open_tasks:
        aid = min(free_at, key=lambda k: (free_at[k], k))
        agent = instance.agent(aid)
        fit = [t for t in open_tasks if agent.carries(t.cargo) and t.request <= agent.capacity]
        task = min(fit or open_tasks, key=lambda t: (man(t.pickup, pos[aid]), t.id))
        open_tasks.remove(task)
        targets[aid] += [task.pickup, task.delivery]
        free_at[aid] += (man(pos[aid], task.pickup) + man(task.pickup, task.delivery)) / agent.speed
        pos[aid] = task.delivery
    return targets


def test_lifelong_warehouse_plan_is_valid():
    inst = generate_instance(np.random.default_rng(7), 10, 20)
    targets = nearest_task_targets(inst)
    p = plan(inst.grid, inst.agents, targets, budget=Budget(solver="dsfc-hcbs", time_limit=60))
    assert p.solver.startswith("lifelong/")
    assert p.replans >= sum(len(t) for t in targets.values()) - len(inst.agents)
    moves = {a.id: a.moves for a in p.agents}
    assert validate(inst.grid, inst.agents, moves, p.tick, targets) == []
    for a in p.agents:
        want = len(targets[a.id])
        assert len(a.arrivals) >= want  # (+1 when it parks off a target at the end)
        assert a.arrivals == sorted(a.arrivals)


def test_lifelong_agents_sharing_a_target_take_turns():
    inst = generate_instance(np.random.default_rng(3), 4, 4)
    shared = inst.tasks[0].delivery
    targets = {a.id: [inst.tasks[i].pickup, shared] for i, a in enumerate(inst.agents)}
    p = plan(inst.grid, inst.agents, targets, budget=Budget(solver="prioritized"))
    moves = {a.id: a.moves for a in p.agents}
    assert validate(inst.grid, inst.agents, moves, p.tick, targets) == []


def test_lifelong_50_agents_200_tasks_conflict_free():
    """The Exp.-2 size; seed 1 needs deadlock breaking (a waiting robot steps aside)."""
    inst = generate_instance(np.random.default_rng(1), 50, 200)
    targets = nearest_task_targets(inst)
    p = plan(inst.grid, inst.agents, targets, budget=Budget(solver="prioritized"))
    assert p.solver == "lifelong/prioritized"
    moves = {a.id: a.moves for a in p.agents}
    assert validate(inst.grid, inst.agents, moves, p.tick, targets) == []
    assert p.replans >= 400
    assert p.stats["sidings"] > 0
    for a in p.agents:  # arrivals are the route's targets (and a parking stop), no sidings
        assert len(targets[a.id]) <= len(a.arrivals) <= len(targets[a.id]) + 1


def test_finished_agents_park_off_every_target():
    from gcbha.planner.lifelong import add_parking, target_zone
    from gcbha.planner.world import AgentSpec, World
    inst = generate_instance(np.random.default_rng(5), 6, 6)
    world = World(inst.grid)
    specs = [AgentSpec(a.id, world.flat(a.pos), a.size, 2 // a.speed,
                       (world.flat(inst.tasks[i].pickup), world.flat(inst.tasks[i].delivery)))
             for i, a in enumerate(inst.agents)]
    parked = add_parking(world, specs)
    zone = target_zone(world, specs)
    for s, q in zip(specs, parked):
        assert q.goals[:len(s.goals)] == s.goals
        if len(q.goals) > len(s.goals):
            assert q.goals[-1] not in zone
