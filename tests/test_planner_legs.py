"""The one leg planner (planner/legs.py) and the service shell around it: reservations follow
where robots really stand; release times hold agents on targets; the validator reads gaps as
waits."""
from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gcbha.planner.api import Budget, PlanningError, plan
from gcbha.planner.legs import Failure, LegPlanner
from gcbha.planner.reservation_book import BODY, OLD
from gcbha.swarm.service import PlannerService
from gcbha.swarm.protocol import PROTOCOL
from gcbha.planner.validate import validate
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent
from gcbha.transport.messages import Decoder, Sender


def corridor(width: int = 9) -> GridMap:
    """A 1-wide corridor (row 1) with one free bay below its middle."""
    half = width // 2
    return GridMap.from_rows(["@" * width, "." * width, "@" * half + "." + "@" * (width - half - 1)])


def agent(i: int, pos, speed: int = 1, size: int = 1) -> Agent:
    return Agent(id=i, pos=pos, capacity=100, cargo=("general",), speed=speed, size=size)


def test_a_robot_that_never_got_its_path_is_reserved_where_it_stands():
    lp = LegPlanner(corridor(), [agent(0, (0, 1)), agent(1, (8, 1))])
    w, res = lp.world, lp.reserved
    # robot 0 asks to go right; the reply is lost, so it stays at (0, 1): until it confirms
    # its path, the planner holds both
    lost = lp.request(0, 1, 1, (0, 1), 0.0, [(3, 1)])
    assert lost.ok and lost.moves[0][:3] == (0, 0, 1)
    assert not res.free(w.flat((0, 1)), 2) and not res.free(w.flat((2, 1)), 2)
    # it asks again at t=3 from where it stands
    assert lp.request(0, 1, 1, (0, 1), 3.0, [(1, 1)]).ok
    for t in (1, 2, 3):  # reserved where it stood, not where the lost path had it
        assert not res.free(w.flat((0, 1)), t)
        assert res.free(w.flat((t, 1)), t)
    # another robot planned now can use the cells the lost path held
    leg = lp.plan(1, [w.flat((2, 1))], 0)
    assert leg and leg.end <= 8


def test_stop_early_releases_the_rest_and_others_use_it():
    grid = corridor()
    lp = LegPlanner(grid, [agent(0, (0, 1)), agent(1, (8, 1))])
    w = lp.world
    assert lp.plan(0, [w.flat((6, 1))], 0)
    # robot 0 stops at (2, 1) at tick 2 instead of going on
    since = lp.book.stand(0, w.flat((2, 1)), 4)
    assert since == 2 and lp.book.where(0) == (2, w.flat((2, 1)))
    # the cells it would have crossed are free again: robot 1 reaches (3, 1) ...
    leg = lp.plan(1, [w.flat((3, 1))], 0)
    assert leg
    # ... and never enters (2, 1), where robot 0 now stands
    assert all(w.flat((2, 1)) not in leg.cells_at(t) for t in range(leg.start_t, leg.end + 5))


def test_a_target_under_a_parked_robot_fails_fast_naming_it():
    grid = corridor()
    lp = LegPlanner(grid, [agent(0, (0, 1)), agent(1, (4, 1))])
    out = lp.plan(0, [lp.world.flat((4, 1))], 0)
    assert isinstance(out, Failure) and out.holders == (1,)
    assert lp.stats.expanded == 0  # no search was run
    assert lp.book.where(0) == (0, lp.world.flat((0, 1)))  # still held where it stands


def test_hold_keeps_the_robot_in_place_until_then():
    lp = LegPlanner(corridor(), [agent(0, (0, 1))])
    leg = lp.request(0, 1, 1, (0, 1), 0.0, [(2, 1)], hold_until=5.0)
    assert leg.ok
    assert all((x0, y0) == (0, 1) for t0, x0, y0, t1, x1, y1 in leg.moves if t0 < 5)
    assert leg.moves[-1][3] == 7


def test_service_drops_a_stale_request_and_keeps_the_newer_path():
    class Bus:
        def serve(self, topic, handler):
            self.handler = handler
            return self  # the subscription handle

        def subscribe_messages(self, topic, handler):
            return self

        def cancel(self):
            pass

    grid = corridor()
    lp = LegPlanner(grid, [agent(0, (0, 1))])
    bus = Bus()
    PlannerService(lp, bus, Sender("s", "planner", protocol=PROTOCOL),
                   Decoder("s", protocol=PROTOCOL))
    robot = Sender("s", 0, protocol=PROTOCOL)
    body = {"agent": 0, "size": 1, "speed": 1, "start": [0, 1], "t0": 0.0,
            "targets": [[3, 1]], "hold_until": 0.0}
    old = robot.encode("plan_request", body, 0.0)
    new = robot.encode("plan_request", {**body, "targets": [[5, 1]]}, 0.0)
    dec = Decoder("s", protocol=PROTOCOL)
    first = dec.decode(asyncio.run(bus.handler(new)))
    assert first.body.ok
    stale = dec.decode(asyncio.run(bus.handler(old)))  # delivered late: must not replace it
    assert not stale.body.ok and stale.body.reason == "stale request"
    assert lp.book.where(0)[1] == lp.world.flat((5, 1))



def test_service_holds_a_departed_robot_along_its_plan_for_as_long_as_its_departure_lags():
    """A departure is seen up to the transport's `departure_lag` after the robot stopped:
    the service holds every cell its plan had it on since then, not only the last time
    unit's."""
    class Bus:
        departure_lag = 0.0

        def serve(self, topic, handler):
            return self

        def subscribe_messages(self, topic, handler):
            return self

        def watch_members(self, handler):
            self.member = handler
            return self

        def cancel(self):
            pass

    def held(lag: float) -> set:
        lp = LegPlanner(corridor(11), [agent(0, (0, 1)), agent(1, (10, 1))])
        assert lp.plan(0, [lp.world.flat((8, 1))], 0)  # at (t, 1) for t <= 8
        bus = Bus()
        bus.departure_lag = lag
        PlannerService(lp, bus, Sender("s", "planner", protocol=PROTOCOL),
                       Decoder("s", protocol=PROTOCOL), clock=lambda: 6.0, time_unit=0.05)
        bus.member("0.0", False)  # seen at t = 6
        return {lp.world.xy(c) for c in lp.reserved.owner_parked[BODY]}

    assert held(0.0) == {(5, 1), (6, 1), (7, 1)}  # a time unit of slack
    assert held(0.2) == {(x, 1) for x in range(2, 8)}  # 0.2 s = 4 time units

def test_release_times_hold_agents_on_their_pickups():
    inst = generate_instance(np.random.default_rng(4), 6, 6)
    targets = {a.id: [t.pickup, t.delivery] for a, t in zip(inst.agents, inst.tasks)}
    release = {a.id: [t.t_start + 40.0, 0.0] for a, t in zip(inst.agents, inst.tasks)}
    p = plan(inst.grid, inst.agents, targets, release=release,
             budget=Budget(solver="dsfc-hcbs", time_limit=60))
    moves = {a.id: a.moves for a in p.agents}
    assert validate(inst.grid, inst.agents, moves, p.tick, targets) == []
    for a in p.agents:
        held_until = release[a.id][0] / p.tick
        # it reaches the pickup, and leaves it no earlier than its release
        assert a.arrivals[1] > a.arrivals[0]
        departures = [m[0] for m in a.moves if m[0] >= a.arrivals[0]
                      and (m[1], m[2]) != (m[4], m[5])]
        assert departures and departures[0] >= held_until - 1e-9


def test_release_times_must_match_the_targets():
    inst = generate_instance(np.random.default_rng(4), 2, 2)
    targets = {inst.agents[0].id: [inst.tasks[0].pickup]}
    with pytest.raises(ValueError, match="release: agent"):
        plan(inst.grid, inst.agents, targets, release={inst.agents[0].id: [1.0, 2.0]})
    with pytest.raises(ValueError, match="release: agent"):
        plan(inst.grid, inst.agents, targets, release={inst.agents[0].id: [float("nan")]})


def test_shared_first_targets_and_2x2_parking_plan_fully():
    """Several agents (2×2 ones among them) with the same first target: one goes first, the
    others follow; all finish parked off every target."""
    inst = generate_instance(np.random.default_rng(11), 10, 10)
    big = [a for a in inst.agents if a.size == 2]
    assert big, "the instance should have a 2x2 agent"
    shared = inst.tasks[0].pickup
    targets = {a.id: [shared, inst.tasks[i % 10].delivery] for i, a in enumerate(inst.agents)}
    p = plan(inst.grid, inst.agents, targets, budget=Budget(solver="dsfc-hcbs", time_limit=60))
    moves = {a.id: a.moves for a in p.agents}
    assert validate(inst.grid, inst.agents, moves, p.tick, targets) == []
    assert p.status == "feasible"


def test_partial_plans_say_what_was_given_up():
    grid = corridor()
    agents = [agent(0, (0, 1)), agent(1, (8, 1))]
    targets = {0: [(8, 1)], 1: [(0, 1)]}  # they must swap in a corridor with one bay
    with pytest.raises(PlanningError):
        plan(grid, agents, targets, budget=Budget(solver="prioritized", lifelong=True,
                                                  park=False, fallback=True, time_limit=0.0))
    p = plan(grid, agents, targets, budget=Budget(solver="prioritized", lifelong=True,
                                                  park=False, partial=True, time_limit=0.0))
    assert p.status == "partial" and p.stats["unfinished"]


def test_validator_reads_a_gap_as_a_wait():
    grid = corridor()
    a, b = agent(0, (0, 1)), agent(1, (2, 1))
    # agent 0 waits (a gap) on (0, 1) from tick 0 to 3, then moves; agent 1 passes (0, 1)'s
    # neighbour only: valid
    moves = {0: [(3, 0, 1, 4, 1, 1)], 1: []}
    assert validate(grid, [a, b], moves, 1.0) == []
    # a robot driving into agent 0 while it waits in the gap collides
    c = agent(2, (1, 1))
    bad = {0: [(3, 0, 1, 4, 1, 1)], 2: [(1, 1, 1, 2, 0, 1)]}
    found = validate(grid, [a, c], bad, 1.0)
    assert any("collides" in v.message for v in found)
    # a move that starts before the previous one ended is still an error
    overlap = {0: [(0, 0, 1, 2, 1, 1), (1, 1, 1, 2, 2, 1)]}
    assert any("starts at tick" in v.message for v in validate(grid, [a], overlap, 0.5))


def test_the_wait_before_a_late_request_stays_reserved():
    """A robot that arrived at tick 3 and asks again at tick 10 stood there in between: a
    request of another robot computed earlier but planned later must still find it there."""
    lp = LegPlanner(corridor(), [agent(0, (0, 1)), agent(1, (8, 1))])
    w, res = lp.world, lp.reserved
    assert lp.request(0, 1, 1, (0, 1), 0.0, [(3, 1)]).ok
    assert lp.request(0, 1, 1, (3, 1), 10.0, [(1, 1)]).ok
    assert all(not res.free(w.flat((3, 1)), t) for t in range(3, 11))
    lp.confirm(0)  # (until then it may still stand there: the reply can be lost)
    assert res.free(w.flat((3, 1)), 13)  # gone once it left


@pytest.mark.parametrize("seed", [2])
def test_swarm_with_late_planner_replies_stays_conflict_free(seed, monkeypatch):
    """Every third reply of the planner service comes after the robot stopped waiting for it
    (the path was planned and reserved all the same): the robot asks again at once, from
    where it still stands, and the service reserves it there. No footprints overlap."""
    from gcbha.swarm.options import SwarmOptions
    from gcbha.swarm.report import build_report
    from gcbha.swarm.scenario import Scenario
    from gcbha.swarm.memory_fleet import run_inprocess
    from gcbha.transport.clock import run_virtual

    handle = PlannerService._handle
    count = {"n": 0}

    async def late(self, payload):
        reply = await handle(self, payload)  # planned and reserved now ...
        count["n"] += 1
        if count["n"] % 3 == 0:
            await asyncio.sleep(60.0)  # ... but answered after the robot gave up
        return reply

    monkeypatch.setattr(PlannerService, "_handle", late)
    inst = generate_instance(np.random.default_rng(seed), 6, 10)
    facts, live = run_virtual(run_inprocess(inst, SwarmOptions(seed=seed), Scenario()))
    report = build_report(inst, facts, "gcbha", "late-replies")
    slots = live["slots"].values()
    assert sum(s.actor.executed.plan_timeouts for s in slots) > 0
    assert report["execution"]["delivered"]
    assert report["stats"]["conflicts"] == 0
    # and what the robots did, standing still between paths included, overlaps nowhere
    moves = {s.agent.id: [tuple(int(v) for v in m) for m in s.actor.executed.moves]
             for s in slots}
    tick = next(s.actor.executed.tick for s in slots if s.actor.executed.moves)
    assert validate(inst.grid, inst.agents, moves, tick) == []


def test_leaving_a_start_does_not_free_the_agent_that_arrived_there():
    """Joint first legs are committed one agent after another: agent 1 ends where agent 0
    started; committing agent 0's leg afterwards must not unpark agent 1."""
    lp = LegPlanner(corridor(), [agent(0, (2, 1)), agent(1, (0, 1))])
    w = lp.world
    from gcbha.planner.paths import Path
    lp.book.commit(1, Path(w, [(0, w.flat((0, 1))), (1, w.flat((1, 1))), (2, w.flat((2, 1)))],
                           1, 1))
    lp.book.commit(0, Path(w, [(0, w.flat((2, 1))), (1, w.flat((3, 1))), (2, w.flat((4, 1)))],
                           1, 1))
    assert lp.reserved.parked.get(w.flat((2, 1))) == 2  # agent 1 still holds its end
    assert lp.book.holders(0, [w.flat((2, 1))]) == (1,)


def test_a_halted_robot_is_held_where_it_stopped_beside_its_plan():
    """Robot 0 drives right along the corridor and goes silent at tick 4: it may stand on
    any cell its plan had it on from tick 3 (the slack) until it could have reached the
    next one. All of that is held for good; its plan stays reserved too (a robot that is
    only cut off still drives it); `resume` gives back what it held before."""
    lp = LegPlanner(corridor(11), [agent(0, (0, 1)), agent(1, (10, 1))])
    x = lp.world.flat
    assert lp.plan(0, [x((5, 1))], 0)  # at (t, t) for t <= 5, then parked on (5, 1)
    assert lp.halt(0, 4, slack=1) == {}
    body = {x((3, 1)), x((4, 1)), x((5, 1))}
    assert set(lp.reserved.owner_parked[BODY]) == body
    assert all(lp.reserved.parked[c] == 3 and lp.reserved.parked_by[c] == BODY for c in body)
    leg = lp.plan(1, [x((4, 1))], 0)  # a target under the body: robot 0 holds it
    assert not leg and leg.holders == (0,)
    lp.resume(0)
    assert lp.reserved.parked.get(x((3, 1))) is None
    assert lp.reserved.parked[x((5, 1))] == 5 and lp.reserved.parked_by[x((5, 1))] == 0


def test_robots_planned_across_a_halted_robot_are_told():
    lp = LegPlanner(corridor(11), [agent(0, (0, 1)), agent(1, (10, 1))])
    x = lp.world.flat
    assert lp.plan(0, [x((2, 1))], 0)  # at (2, 1) from tick 2; then home again at 3..5
    assert lp.plan(0, [x((0, 1))], 3)
    assert lp.plan(1, [x((1, 1))], 0)  # planned behind robot 0: through (2, 1) at about 9
    assert list(lp.halt(0, 2)) == [1]  # robot 0 died on (2, 1) at tick 2
    assert lp.halt(0, 5) == {}  # (or at home, at 5: nobody's way)
    assert lp.request(1, 1, 1, (9, 1), 1.0, [(1, 1)]).ok is True
    # the robot's own next request lifts its body hold: it says where it stands (and that
    # stays held until it confirms the new path, as robot 1's start does)
    assert lp.request(0, 1, 1, (0, 1), 6.0, [(0, 1)]).ok
    assert {o - BODY: c for o, c in lp.reserved.owner_parked.items() if BODY <= o < OLD} \
        == {0: [x((0, 1))], 1: [x((9, 1))]}


def test_where_a_robot_asked_from_is_held_until_it_confirms_its_path():
    """A reply can be lost, and then the robot still stands where it asked from: that cell
    stays held (and is part of its body should it go silent) until it confirms."""
    lp = LegPlanner(corridor(11), [agent(0, (0, 1)), agent(1, (10, 1))])
    x, res = lp.world.flat, lp.reserved
    assert lp.request(0, 1, 1, (0, 1), 0.0, [(4, 1)]).ok
    assert not res.free(x((0, 1)), 30)
    assert lp.halt(0, 2) == {} and set(res.owner_parked[BODY]) == {x((0, 1)), x((2, 1)),
                                                                   x((3, 1))}
    lp.resume(0)
    assert set(res.owner_parked[BODY]) == {x((0, 1))}
    lp.confirm(0)
    assert BODY not in res.owner_parked and res.free(x((0, 1)), 30)
    assert lp.request(0, 1, 1, (4, 1), 5.0, [(2, 1)]).ok
    assert lp.request(0, 1, 1, (4, 1), 6.0, [(1, 1)]).ok  # the next request lifts it too
    assert set(res.owner_parked[BODY]) == {x((4, 1))}


def test_etas_are_the_planned_arrivals_and_late_names_the_deadlines_missed():
    from gcbha.planner.legs import etas_of, late
    lp = LegPlanner(corridor(), [agent(0, (0, 1)), agent(1, (8, 1))])
    leg = lp.request(0, 1, 1, (0, 1), 0.0, [(3, 1), (1, 1)], hold_until=2.0)
    assert leg.ok and leg.etas == [5.0, 7.0]  # held 2, three cells, back two
    assert etas_of(leg.moves, leg.tick, 1, (0, 1), [(3, 1), (1, 1)]) == leg.etas
    assert lp.etas(0) == leg.etas
    assert late(leg.etas, [6.0, 6.5]) == [1]
    assert late(leg.etas, [None, 8.0], margin=1.5) == [1]  # within the margin of t_end
    assert late([None], [100.0]) == [0]  # never reached: missed
    # robot 1 comes down the corridor into the bay at ticks 12-17: robot 0's path to (7, 1)
    # waits for it, and its ETA says so where a distance estimate (6 cells) would not
    assert lp.request(1, 1, 1, (8, 1), 0.0, [(4, 2)], hold_until=12.0).ok
    leg = lp.request(0, 1, 1, (1, 1), 7.0, [(7, 1)])
    assert leg.ok and leg.etas[0] > 7.0 + 6
    assert late(leg.etas, [15.0]) == [0]


def test_etas_of_a_2x2_footprint_count_a_target_under_any_of_its_cells():
    from gcbha.planner.legs import etas_of
    moves = [(0, 0, 0, 1, 1, 0), (1, 1, 0, 2, 2, 0), (2, 2, 0, 5, 2, 0)]
    assert etas_of(moves, 0.5, 2, (0, 0), [(2, 1), (3, 0), (9, 9)]) == [0.5, 1.0, None]


def test_free_between_sees_paths_and_holds_of_others_even_under_its_own():
    lp = LegPlanner(corridor(), [agent(0, (0, 1)), agent(1, (8, 1))])
    w = lp.world
    x = w.flat((5, 1))
    assert lp.plan(1, [w.flat((2, 1))], 0)  # robot 1 crosses (5, 1) at tick 3, parks at (2, 1)
    assert lp.book.free_between(0, x, 4, 9) and not lp.book.free_between(0, x, 0, 3)
    y = w.flat((2, 1))
    assert lp.book.free_between(0, y, 0, 5) and not lp.book.free_between(0, y, 0, 6)
    lp.reserved.park(0, [y], 1)  # its own hold over robot 1's: robot 1's still counts
    assert lp.book.free_between(0, y, 0, 5) and not lp.book.free_between(0, y, 0, 6)


def test_a_leg_ending_on_a_station_goes_on_to_a_siding_and_frees_the_station():
    # an open 9x5 floor; a shared station at (4, 2): two robots bound for it
    grid = GridMap.from_rows(["." * 9] * 5)
    from gcbha.planner.legs import footprint_zone
    from gcbha.planner.world import World
    world = World(grid)
    station = world.flat((4, 2))
    zone = footprint_zone(world, {station}, [1])
    lp = LegPlanner(world, [agent(0, (0, 2)), agent(1, (8, 2))], keep_clear=zone)
    first = lp.request(0, 1, 1, (0, 2), 0.0, [(4, 2)])
    assert first.ok and first.etas == [4.0]
    end = tuple(first.moves[-1][4:6])
    assert end != (4, 2) and world.flat(end) not in zone  # it did not stop on the station
    assert max(abs(end[0] - 4), abs(end[1] - 2)) <= 3  # a siding nearby
    # the other robot gets the station right after, not "target held by robot 0"
    second = lp.request(1, 1, 1, (8, 2), 0.0, [(4, 2)])
    assert second.ok and second.etas[0] <= 6.0
    # without the zone the first robot holds the station for good and the second must wait
    held = LegPlanner(world, [agent(0, (0, 2)), agent(1, (8, 2))])
    assert held.request(0, 1, 1, (0, 2), 0.0, [(4, 2)]).ok
    assert not held.request(1, 1, 1, (8, 2), 0.0, [(4, 2)]).ok


def test_no_siding_to_be_had_ends_the_leg_on_its_station_as_before():
    grid = corridor()  # the only free cells are the corridor and one bay: all in the zone
    from gcbha.planner.legs import footprint_zone
    world = LegPlanner(grid).world
    zone = footprint_zone(world, set(range(world.NC)), [1])
    lp = LegPlanner(world, [agent(0, (0, 1))], keep_clear=zone)
    leg = lp.request(0, 1, 1, (0, 1), 0.0, [(3, 1)])
    assert leg.ok and tuple(leg.moves[-1][4:6]) == (3, 1)


def test_a_robot_due_soon_where_one_stopped_is_told_at_once():
    """The notice period repeats a `replan`; a robot newly found crossing a stopped robot
    within that period is told at once, not at the next period (it may be a tick from the
    crossing), and one due later with the next period's notice."""
    from gcbha.transport.clock import run_virtual

    class Bus:
        def __init__(self):
            self.sent = []

        def serve(self, topic, handler):
            return self

        def subscribe_messages(self, topic, handler):
            return self

        def cancel(self):
            pass

        async def publish(self, topic, payload):
            self.sent.append((asyncio.get_running_loop().time(), payload))

    async def scenario(at_once):
        bus = Bus()
        service = PlannerService(LegPlanner(corridor(), [agent(0, (0, 1)), agent(1, (8, 1))]),
                                 bus, Sender("s", "planner", protocol=PROTOCOL),
                                 Decoder("s", protocol=PROTOCOL), notice_every_s=1.0)
        t0 = asyncio.get_running_loop().time()
        tpu = service.planner.tpu
        service._tell({0: 10 * tpu}, 0.0)
        await asyncio.sleep(0.3)
        service._tell({1: 4 * tpu}, 0.3, at_once=at_once)
        service._tell({0: 12 * tpu}, 0.3)  # (no news: robot 0 is due sooner already)
        await asyncio.sleep(1.1)
        await service.close()
        dec = Decoder("s", protocol=PROTOCOL)
        return [(round(t - t0, 6), [r for r, _ in body.robots], dict(body.due))
                for t, p in bus.sent for body in (dec.decode(p).body,)]

    both = {0: 10.0, 1: 4.0}  # (each robot with the time its path meets the robot in the way)
    assert run_virtual(scenario(True)) == [(0.0, [0], {0: 10.0}), (0.3, [0, 1], both),
                                           (1.3, [0, 1], both)]
    assert run_virtual(scenario(False)) == [(0.0, [0], {0: 10.0}), (1.0, [0, 1], both)]


def test_a_path_asked_for_ahead_keeps_the_old_one_reserved_until_the_robot_confirms():
    """A robot asks for its next path from a point ahead on the path it walks. Until it
    confirms, its reply may come too late and it drives on along the old path: that stays
    reserved, end included, beside the new one; confirming frees it. A request that finds
    no path keeps it too (the robot drives on), until the robot's next request."""
    lp = LegPlanner(GridMap.from_rows(["." * 12, "." * 12]), [agent(0, (0, 0)),
                                                              agent(1, (11, 1))])
    x, res = lp.world.flat, lp.reserved
    assert lp.request(0, 1, 1, (0, 0), 0.0, [(10, 0)]).ok  # along row 0, at (4, 0) at tick 4
    lp.confirm(0)
    assert not res.free(x((7, 0)), 7) and not res.free(x((10, 0)), 50)
    leg = lp.request(0, 1, 1, (4, 0), 4.0, [(4, 1)])  # asked ahead: turn down at (4, 0)
    assert leg.ok and leg.moves[0][1:3] == (4, 0)
    assert not res.free(x((7, 0)), 7) and not res.free(x((10, 0)), 50)  # the old rest
    assert not res.free(x((4, 1)), 50)  # and the new end
    assert set(res.owner_parked[OLD]) == {x((10, 0))}
    # asked again from the same point (the reply was lost), then from further on along
    # the old path (the reply came too late: it drove on): the old path is its plan again
    assert lp.request(0, 1, 1, (4, 0), 4.0, [(4, 1)]).ok
    assert set(res.owner_parked[OLD]) == {x((10, 0))} and not res.free(x((7, 0)), 7)
    assert lp.request(0, 1, 1, (6, 0), 6.0, [(6, 1)]).ok
    assert not res.free(x((5, 0)), 5) and not res.free(x((7, 0)), 7)
    assert set(res.owner_parked[OLD]) == {x((10, 0))}
    lp.confirm(0)
    assert res.free(x((7, 0)), 7) and res.free(x((10, 0)), 50) and OLD not in res.owner_parked
    assert res.free(x((4, 1)), 50) and not res.free(x((6, 1)), 50)
    # a request from ahead that finds no path: the robot drives on, and the path stays
    lp.request(0, 1, 1, (6, 1), 7.0, [(0, 1)])
    lp.confirm(0)
    assert not res.free(x((4, 1)), 9)
    assert not lp.request(0, 1, 1, (4, 1), 9.0, [(11, 1)]).ok  # (robot 1 stands there)
    assert not res.free(x((3, 1)), 10) and not res.free(x((0, 1)), 50)
