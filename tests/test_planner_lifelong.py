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
    for a in p.agents:  # arrivals are the route's targets (and a parking stop), no sidings
        assert len(targets[a.id]) <= len(a.arrivals) <= len(targets[a.id]) + 1


def test_lifelong_deadlocks_are_broken_by_a_waiting_robot_stepping_aside():
    """Seed 1 of the Exp.-2 size, each leg planned only at its agent's own event (no legs
    planned ahead or through targets): robots wait for each other's targets, and one steps
    aside to let the others go."""
    from gcbha.planner.api import make_specs
    from gcbha.planner.lifelong import add_parking, lifelong
    from gcbha.planner.world import World
    inst = generate_instance(np.random.default_rng(1), 50, 200)
    targets = nearest_task_targets(inst)
    world = World(inst.grid)
    specs = add_parking(world, make_specs(world, inst.agents, targets, 2))
    out = lifelong(world, specs, None, ahead=False, relax=False, just_in_time=False)
    assert out.sidings > 0 and not out.unfinished
    moves = {s.id: [(t0, *world.xy(u), t1, *world.xy(v)) for t0, u, t1, v in p.moves()]
             for s, p in zip(specs, out.paths)}
    assert validate(inst.grid, inst.agents, moves, 0.5, targets) == []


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


def _corridor_world(width: int, bay: int):
    """Row 1 a 1-wide corridor; one free bay below it at x = `bay`."""
    from gcbha.planner.world import World
    from gcbha.scenarios.grid import GridMap
    return World(GridMap.from_rows(["@" * width, "." * width,
                                    "@" * bay + "." + "@" * (width - bay - 1)]))


def _arrivals(world, specs, **flags):
    from gcbha.planner.lifelong import lifelong
    out = lifelong(world, specs, None, **flags)
    moves = {}
    for s, p in zip(specs, out.paths):
        moves[s.id] = [(t0, *world.xy(u), t1, *world.xy(v)) for t0, u, t1, v in p.moves()]
    return out, moves


def test_a_leg_passes_through_a_target_others_cross_later():
    """Agent 1's target lies on agent 0's way, crossed at tick 10: it need not wait for that
    (a leg must end where it may stay, so it would); it comes at once and leaves by its next
    leg before agent 0 passes."""
    from gcbha.planner.world import AgentSpec
    from gcbha.scenarios.model import Agent
    world = _corridor_world(16, 11)
    f = world.flat
    specs = [AgentSpec(0, f((0, 1)), 1, 1, (f((15, 1)),)),
             AgentSpec(1, f((11, 2)), 1, 1, (f((10, 1)), f((11, 2))))]
    agents = [Agent(0, (0, 1)), Agent(1, (11, 2))]
    fast, moves = _arrivals(world, specs)
    assert fast.paths[1].arrivals[0] <= 3
    assert validate(world.grid, agents, moves, 1.0) == []
    slow, moves = _arrivals(world, specs, relax=False)
    assert slow.paths[1].arrivals[0] >= 11
    assert validate(world.grid, agents, moves, 1.0) == []


def test_an_agent_waiting_on_a_target_is_planned_on_so_the_next_comes_just_after():
    """Agent 0 waits on its pickup (3, 1) until tick 20; agent 1 needs that cell. Planning
    agent 0's next leg at once tells agent 1 when the cell is free: it drives meanwhile and
    arrives just after, not a whole journey after agent 0's own event."""
    from gcbha.planner.world import AgentSpec
    from gcbha.scenarios.model import Agent
    world = _corridor_world(16, 8)
    f = world.flat
    specs = [AgentSpec(0, f((3, 1)), 1, 1, (f((3, 1)), f((0, 1)))),
             AgentSpec(1, f((14, 1)), 1, 1, (f((3, 1)), f((8, 2))))]
    agents = [Agent(0, (3, 1)), Agent(1, (14, 1))]
    release = [[20, 0], [0, 0]]
    fast, moves = _arrivals(world, specs, release=release)
    assert 20 < fast.paths[1].arrivals[0] <= 23
    assert validate(world.grid, agents, moves, 1.0) == []
    assert (fast.legs[2].agent, fast.legs[2].target, fast.legs[2].planned) == (1, 0, 0)
    slow, moves = _arrivals(world, specs, release=release, ahead=False)
    assert slow.paths[1].arrivals[0] >= 30
    assert validate(world.grid, agents, moves, 1.0) == []


def test_an_agent_reaches_a_pickup_shortly_before_t_start_instead_of_standing_on_it():
    from gcbha.planner.lifelong import JIT_MARGIN
    from gcbha.planner.world import AgentSpec
    world = _corridor_world(16, 8)
    f = world.flat
    specs = [AgentSpec(0, f((0, 1)), 1, 1, (f((10, 1)), f((8, 2))))]
    out, _ = _arrivals(world, specs, release=[[40, 0]])
    assert out.paths[0].arrivals[0] == 40 - JIT_MARGIN
    early, _ = _arrivals(world, specs, release=[[40, 0]], just_in_time=False)
    assert early.paths[0].arrivals[0] == 10
