"""The in-process swarm under every fault scenario: agreement, nothing held twice or by the
dead, every task accounted for; and the same seed gives the same message trace."""
from __future__ import annotations

import numpy as np
import pytest

from gcbha.agents.executed import EventKind
from gcbha.swarm.protocol import PROTOCOL
from gcbha.swarm.scenario import builtin_names, scenario_from_dict
from gcbha.scenarios.generate import generate_instance
from gcbha.transport.clock import run_virtual

from swarms import SwarmRun, run_swarm, small_instance


def _run(scenario: str | None, seed: int, n_agents: int = 6, n_tasks: int = 10,
         **options) -> SwarmRun:
    return run_swarm(small_instance(seed, n_agents, n_tasks), seed=seed, scenario=scenario,
                     **options)


@pytest.mark.parametrize("name", builtin_names())
@pytest.mark.parametrize("seed", range(1, 6))
def test_fault_scenarios_hold(name, seed):
    """Every scenario: the live robots agree, every piece is accounted for, nothing is
    delivered twice, no executed moves overlap, the dead hold only what they delivered; and
    where no robot dies, no piece is in two robots' routes (a partition longer than
    dead-after commits some pieces on both sides: one robot keeps each)."""
    _run(name, seed).check(
        none_held_twice=name in ("lossy-30", "duplicate-reorder", "partition-heal",
                                 "partition-long"))


@pytest.mark.parametrize("name", ["lossy-30", "chaos"])
@pytest.mark.parametrize("seed", range(1, 4))
def test_relaying_or_not_holds_too(name, seed):
    for relay in ("on", "off"):
        _run(name, seed, relay=relay).check()


def test_adopted_news_is_relayed_only_once_states_go_missing():
    """On a clean bus every robot hears the sender itself: without relays (what `auto` does
    while nothing is missing) the run agrees just the same, with fewer states sent. Over
    lossy links robots count the states they missed and `auto` starts relaying."""
    sent = {}
    for relay in ("off", "auto", "on"):
        r = _run(None, 3, n_agents=10, n_tasks=16, relay=relay)
        r.check()
        sent[relay] = r.extra["bus"].stats.sent
        assert all(s.actor.member.liveness.states_missed == 0 for s in r.slots)
    assert sent["off"] == sent["auto"] < sent["on"]
    for relay in ("off", "auto"):
        r = _run("lossy-30", 3, n_agents=10, n_tasks=16, relay=relay)
        r.check()
        members = [s.actor.member for s in r.slots]
        assert all(0.15 < m.liveness.loss() < 0.45 for m in members)  # about the 30 % configured
        assert all(m.liveness.relaying() == (relay == "auto") for m in members)


def test_a_robot_cancelled_as_it_is_woken_stops():
    """The launcher cancels every robot at the end of a run. One whose wake-up came in the
    same instant must stop too: with asyncio.wait_for (Python 3.11) it ran on, and the
    launcher waited for it for ever."""
    import asyncio

    from gcbha.swarm.actor import RobotActor
    from gcbha.agents.member import SwarmMember
    from gcbha.planner.distance import make_estimator
    from gcbha.transport.memory import MemoryBus
    from gcbha.transport.messages import Decoder, Sender

    inst = generate_instance(np.random.default_rng(3), 2, 2)
    agent = inst.agents[0]
    decoder = Decoder("gcbha", protocol=PROTOCOL)
    bus = MemoryBus("gcbha", np.random.default_rng(0), decoder=decoder)
    member = SwarmMember(agent, inst.agents, make_estimator("eq8", inst.grid, inst.layout))
    actor = RobotActor(member, bus.endpoint(str(agent.id)),
                       Sender("gcbha", agent.id, protocol=PROTOCOL), decoder)

    async def main() -> bool:
        robot = asyncio.create_task(actor.run(asyncio.get_running_loop().time()))
        await asyncio.sleep(0.5)  # it waits for a wake-up (send gap 0.1, period 1)
        actor._wake.set()
        robot.cancel()
        await asyncio.sleep(5.0)
        return robot.cancelled()

    assert run_virtual(main())


def test_clean_run_delivers_and_agrees():
    r = _run(None, 3)
    r.check(some_delivered=True, none_held_twice=True)
    assert "loop_lag" not in r.report["stats"]  # (the virtual clock waits for the loop)


def test_same_seed_same_trace():
    hashes = [_run("lossy-30", 5).extra["bus"].trace_hash() for _ in range(2)]
    assert hashes[0] == hashes[1]
    assert _run("lossy-30", 6).extra["bus"].trace_hash() != hashes[0]


def test_crash_releases_and_reauctions():
    r = _run("crash-3", 4, n_agents=8, n_tasks=12)
    r.check()
    crashed = {f["robot"] for f in r.report["faults"] if f["event"] == "crash"}
    assert len(crashed) == 3
    for s in r.slots:
        if s.alive:
            assert crashed <= set(s.actor.member.liveness.dead)


@pytest.mark.parametrize("seed", [3, 4])
def test_robots_plan_around_a_robot_that_died_on_its_way(seed):
    """Robots die mid-walk (crash-walking, 20 robots): each body stays where it stopped,
    and the conflict count holds it there to the end. The planner holds it too, and robots
    whose paths it had reserved across a body were told to re-plan, so nobody drives over
    it. (On these seeds some robot's path crossed a body.)"""
    r = _run("crash-walking", seed, n_agents=20, n_tasks=40)
    r.check()
    crashes = [f for f in r.report["faults"] if f["event"] == "crash"]
    service = r.extra["planner"]
    assert len(crashes) == 3 and service.halts >= 3  # (shutdown may add more)
    assert service.notices > 0
    assert sum(a.executed.replans for a in r.actors()) > 0  # someone was on its way across a body


@pytest.mark.parametrize("name", ["lossy-30", "crash-3"])
def test_real_time_runs_hold_too(name):
    """As users run it: the wall clock, here 50 ms per time unit, so that lossy-30's delays
    (20-200 ms) stay within dead-after as they do at the default second per time unit (at
    20 ms per time unit they reached 10 time units, twice dead-after)."""
    r = run_swarm(small_instance(7, 5, 6), seed=7, scenario=name, realtime=True,
                  time_unit=0.05)
    r.check()
    assert r.report["stats"]["loop_lag"]["samples"] > 0  # (the wall clock's loop is sampled)


def test_lossy_links_declare_no_live_robot_dead():
    """30 % loss on every link: silence on one link is not death while peers still hear the
    robot (second-hand stamps), so no live robot is ever declared dead."""
    r = _run("lossy-30", 2, n_agents=14, n_tasks=24)
    r.check()
    for slot in r.slots:
        assert slot.alive and not slot.actor.member.liveness.dead, \
            f"robot {slot.agent.id} declared {slot.actor.member.liveness.dead} dead"


def test_second_hand_stamps_keep_a_member_alive():
    """Sans-IO: robot 0 never hears robot 2 directly, but robot 1 keeps saying it did."""
    from gcbha.agents.core import ConsensusState
    from gcbha.agents.member import SwarmMember
    from gcbha.planner.distance import make_estimator

    inst = generate_instance(np.random.default_rng(0), 3, 2)
    d = make_estimator("eq8", inst.grid, inst.layout)
    me = SwarmMember(inst.agents[0], inst.agents, d)
    dead_after = me.config.dead_after
    t = 0.0
    while t < 3 * dead_after:
        t += 1.0
        me.on_state(1, 0, ConsensusState.of(1, {}, np.array([-np.inf, t - 1.0, t - 0.5])), [], t)
        me.step(t)
    assert me.liveness.dead == {}
    while t < 5 * dead_after:  # robot 1 stops hearing 2: after dead-after, 2 is dead
        t += 1.0
        me.on_state(1, 0, ConsensusState.of(1, {}, np.array([-np.inf, t - 1.0, 3 * dead_after - 0.5])),
                    [], t)
        me.step(t)
    assert set(me.liveness.dead) == {2}


def test_an_expired_item_leaves_every_view_even_its_winners():
    """Sans-IO: the winner of an item whose deadline passes drops it too (with what it won
    after it), so the robots that dropped it still agree with the winner and can commit."""
    from gcbha.agents.member import SwarmMember
    from gcbha.planner.distance import make_estimator

    inst = generate_instance(np.random.default_rng(4), 2, 6)
    d = make_estimator("eq8", inst.grid, inst.layout)
    me = SwarmMember(inst.agents[0], inst.agents, d)
    me.on_tasks(list(inst.tasks), 0.0)
    me.step(0.0)
    assert me.core.bundle, "the robot bids on something"
    first = me.core.bundle[0]
    deadline = me.core.items[first].t_end
    me.step(deadline + 1.0)
    assert first not in me.core.items and first not in me.views()
    assert all(me.core.items[j].t_end >= deadline + 1.0 for j in me.core.bundle)


def test_conflicts_count_a_robot_standing_between_moves():
    """A gap between two moves is a wait where the robot stands: another robot passing
    through that cell meanwhile is a conflict."""
    from gcbha.swarm.report import count_conflicts

    standing = {"id": 0, "size": 1, "moves": [[0.0, 4, 5, 1.0, 5, 5], [9.0, 5, 5, 10.0, 6, 5]]}
    passing = {"id": 1, "size": 1, "moves": [[3.0, 5, 4, 4.0, 5, 5], [4.0, 5, 5, 5.0, 5, 6]]}
    elsewhere = {"id": 2, "size": 1, "moves": [[3.0, 8, 4, 4.0, 8, 5]]}
    assert count_conflicts(None, [standing, passing], 1.0) == 1
    assert count_conflicts(None, [standing, elsewhere], 1.0) == 0


def test_a_state_from_outside_the_fleet_is_dropped_and_counted():
    """A state whose stamps do not cover this fleet, or whose sender is not in it, is
    malformed here: dropped and counted, and the robot's view does not move."""
    from gcbha.swarm.actor import RobotActor
    from gcbha.agents.member import SwarmMember
    from gcbha.agents.protocol import state_body
    from gcbha.agents.core import ConsensusState
    from gcbha.planner.distance import make_estimator
    from gcbha.transport.memory import MemoryBus
    from gcbha.transport.messages import Decoder, Sender

    inst = generate_instance(np.random.default_rng(0), 3, 2)
    d = make_estimator("eq8", inst.grid, inst.layout)
    member = SwarmMember(inst.agents[0], inst.agents, d)
    decoder = Decoder("sw", protocol=PROTOCOL)

    async def main():
        bus = MemoryBus("sw", np.random.default_rng(0), {})
        actor = RobotActor(member, bus.endpoint("0"), Sender("sw", 0, 0, protocol=PROTOCOL),
                           decoder)
        forged = {5: (1, 1e9)}
        cases = [(1, np.zeros(2)),  # a fleet of two
                 (999, np.zeros(3))]  # a sender outside the fleet
        for src, stamps in cases:
            body = state_body(ConsensusState.of(src, forged, stamps), [], [], "bidding")
            msg = decoder.decode(Sender("sw", src, 0, protocol=PROTOCOL).encode("state", body, 0.0))
            assert msg is not None
            actor._on_message("state", msg)
        return actor.transport.stats.dropped_malformed

    assert run_virtual(main()) == 2
    assert member.core.bids == {} and member.liveness.peers == {}


def test_on_a_lossy_link_every_delivery_a_robot_made_is_reported():
    """Delivery reports go unacknowledged: each is sent again with the robot's next states,
    so that a 30 % lossy link does not turn delivered pieces into missed ones."""
    r = _run("lossy-30", 2, n_agents=10, n_tasks=16)
    made = {e.task for a in r.actors() for e in a.executed.of_kind(EventKind.DELIVERY)}
    assert made and made == {d["piece"] for d in r.report["execution"]["delivered"]}


def test_robots_win_orders_after_their_first_delivery_and_serve_them():
    """Multi-trip routes: robots commit routes of several trips and win more while they
    drive; with the whole fleet's service counted, most pieces arrive on time."""
    r = _run(None, 101, n_agents=20, n_tasks=40)
    r.check()
    ex = r.report["execution"]
    trips = [c for s in r.slots for c in s.actor.executed.commits]
    assert any(len(pieces) > 1 for _, pieces in trips)
    pieces = len(ex["delivered"]) + len(ex["missed"]) + len(ex["open"])
    on_time = sum(not d["late"] for d in ex["delivered"])
    assert on_time >= 0.9 * pieces, f"{on_time} of {pieces} on time"


def test_a_robot_that_would_deliver_late_hands_the_piece_back_and_another_delivers_it():
    """20 robots, 40 orders, seed 2: one robot's planned path shows a piece of its route
    can no longer be delivered in time; it hands the piece back (it never delivers it), and
    another robot wins it and delivers it on time. On seed 3 nobody can take such a piece
    in time, and the report says it was handed back."""
    r = _run(None, 2, n_agents=20, n_tasks=40)
    r.check()
    gave = {(s.agent.id, e.task) for s in r.slots for a in (*s.history, s.actor)
            for e in a.executed.of_kind(EventKind.HANDED_BACK)}
    assert gave
    delivered = {d["piece"]: d for d in r.report["execution"]["delivered"]}
    for robot, piece in gave:
        assert piece in delivered and delivered[piece]["agent"] != robot
        assert not delivered[piece]["late"]
    r = _run(None, 3, n_agents=20, n_tasks=40)
    r.check()
    assert any(m["reason"].startswith("handed back by robot")
               for m in r.report["execution"]["missed"])


def test_a_robot_cut_off_until_the_end_is_reported_so_and_the_run_does_not_claim_agreement():
    """Robot 5 alone behind a partition from t=6 to past the run's end: the others declare
    it dead and take over what it held, it goes on with what it committed, and the report
    names it cut off (every other robot's last state believes it dead) instead of calling
    the disagreement an auction that never converged."""
    inst = small_instance(1, 6, 10)
    sc = scenario_from_dict({"name": "cut-off", "link": {"partitions": [
        {"start": 6.0, "end": 10_000.0, "groups": [[5], [0, 1, 2, 3, 4]]}]}},
        [a.id for a in inst.agents], np.random.default_rng(1))
    r = run_swarm(inst, seed=1, scenario=sc)
    assert r.report["cut_off"] == [5]
    views = r.report["final_views"]
    assert not all(v["winners"] == views[0]["winners"] for v in views)
    # and the rest holds, but for the pieces it held: both sides deliver those
    r.check(live_robots_agree=False, none_delivered_twice=False)
