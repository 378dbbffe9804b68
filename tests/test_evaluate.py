"""The evaluator: routes re-timed with exact grid distances, hand-checked on the tiny warehouse."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from gcbha.agents.allocation import Allocation, AgentRoute, allocation_from_dict
from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.agents.evaluate import evaluate
from gcbha.agents.score import eq9
from gcbha.agents.tasks import RoutePoint
from gcbha.planner.distance import Exact
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import Instance, Task


def one_route(instance: Instance, agent_id: int, task: Task, predicted: float = 1.0,
              unassigned=()) -> Allocation:
    points = [RoutePoint(task, "pickup", task.pickup, 0.0),
              RoutePoint(task, "delivery", task.delivery, 0.0)]
    return Allocation("hand", "euclid", [AgentRoute(agent_id, [task], points, 0.0, predicted)],
                      list(unassigned))


def test_exact_retiming_by_hand(tiny_hand_instance):
    inst = tiny_hand_instance
    task = inst.tasks[0]
    exact = Exact(inst.grid)
    to_pick = exact((0, 0), task.pickup)
    carry = exact(task.pickup, task.delivery)
    ev = evaluate(inst, one_route(inst, 0, task, predicted=123.0, unassigned=[(1, "why")]))
    t_pick = max(task.t_start, to_pick)
    assert ev.score == pytest.approx(eq9(task, t_pick, t_pick + carry, inst.params.lam))
    assert ev.score_predicted == 123.0
    assert (ev.orders, ev.orders_on_time, ev.pieces_on_time, ev.pieces_routed) == (2, 1, 1, 1)
    assert ev.reasons() == {"why": 1}


def test_waits_at_the_pickup_and_a_late_piece_earns_nothing(tiny_hand_instance):
    inst = tiny_hand_instance
    exact = Exact(inst.grid)
    base = inst.tasks[0]
    d = exact((0, 0), base.pickup) + exact(base.pickup, base.delivery)
    waiting = Task(0, base.pickup, base.delivery, t_start=30.0, t_end=30.0 + d, request=20.0,
                   value=200.0)
    inst.tasks[0] = waiting
    ev = evaluate(inst, one_route(inst, 0, waiting))
    assert ev.score == pytest.approx(eq9(waiting, 30.0, 30.0 + exact(base.pickup,
                                                                      base.delivery), 0.1))
    late = Task(0, base.pickup, base.delivery, t_start=0.0, t_end=d - 1, request=20.0,
                value=200.0)
    inst.tasks[0] = late
    ev = evaluate(inst, one_route(inst, 0, late))
    assert ev.score == 0.0 and ev.orders_on_time == 0
    assert [(m.reason, m.by) for m in ev.misses] == [("late", 1.0)]


def test_speed_and_footprint_count(tiny_hand_instance):
    """Agent 1 is 2x2 at speed 2: its distances are its own footprint's, halved in time."""
    inst = tiny_hand_instance
    task = inst.tasks[1]
    exact = Exact(inst.grid)
    t_pick = max(task.t_start, exact((0, 4), task.pickup, 2) / 2)
    t_drop = t_pick + exact(task.pickup, task.delivery, 2) / 2
    ev = evaluate(inst, one_route(inst, 1, task))
    assert ev.score == pytest.approx(eq9(task, t_pick, t_drop, inst.params.lam))


def test_unreachable_target_is_a_miss_not_a_crash(tiny_hand_instance):
    inst = tiny_hand_instance
    blocked = next((x, y) for y in range(inst.grid.height) for x in range(inst.grid.width)
                   if not inst.grid.is_free((x, y)))
    t = Task(0, blocked, (1, 3), 0.0, 50.0, 20.0, value=200.0)
    inst.tasks[0] = t
    ev = evaluate(inst, one_route(inst, 0, t))
    assert ev.score == 0.0
    assert [m.reason for m in ev.misses] == ["unreachable"]


@pytest.mark.parametrize("algorithm", ["gcbha", "cbga", "ta-priority"])
def test_an_exact_allocator_is_predicted_as_evaluated(algorithm):
    """With exact distances an allocator's own prediction is the evaluated score."""
    inst = generate_instance(np.random.default_rng(3), 4, 10)
    a = allocate(inst, AllocConfig(algorithm, estimator="exact"))
    ev = evaluate(inst, a)
    assert ev.score == pytest.approx(a.total_score, rel=1e-9)
    assert ev.late == []
    assert ev.pieces_on_time == sum(len(r.tasks) for r in a.agents)


def test_round_trip_through_the_file(tmp_path):
    inst = generate_instance(np.random.default_rng(5), 4, 10)
    a = allocate(inst, AllocConfig("cbga"))
    assert not math.isclose(evaluate(inst, a).score, a.total_score)  # Euclid is optimistic
    back = allocation_from_dict(inst, a.to_dict())
    assert evaluate(inst, back).to_dict() == evaluate(inst, a).to_dict()


def test_check_and_allocate_print_the_evaluation(tmp_path):
    from gcbha.scenarios.formats import save_instance

    inst = generate_instance(np.random.default_rng(5), 4, 10)
    save_instance(inst, tmp_path / "i.json")
    run = [sys.executable, "-m", "gcbha.main"]
    out = subprocess.run([*run, "allocate", str(tmp_path / "i.json"), "--algorithm", "cbga",
                          "-o", str(tmp_path / "a.json")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "exact re-timing" in out.stdout and "orders on time" in out.stdout
    out = subprocess.run([*run, "check", str(tmp_path / "i.json"), str(tmp_path / "a.json")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "valid" in out.stdout and "orders on time" in out.stdout
