"""SwarmMember (agents/member.py), sans-IO: piece ids, settling and committing, incarnations,
counting missed states, dead members and what a withdrawn token means."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from gcbha.agents.liveness import Peer
from gcbha.agents.member import EXECUTING, SwarmMember
from gcbha.agents.pieces import PIECE_ID_BASE, pieces
from gcbha.agents.swarm_config import SwarmConfig
from gcbha.planner.distance import make_estimator
from gcbha.scenarios.generate import generate_instance


def world(seed=1, agents=3, tasks=4):
    inst = generate_instance(np.random.default_rng(seed), agents, tasks)
    return inst, make_estimator("exact", inst.grid, inst.layout)


def test_a_pieces_id_depends_on_its_order_alone():
    inst, _ = world()
    big = replace(inst.tasks[0], id=7, request=450.0)  # more than any robot carries
    other = replace(inst.tasks[1], id=3, request=250.0)
    alone = [p.id for p in pieces([big], inst.agents)]
    behind = [p.id for p in pieces([other, big], inst.agents) if p.parent == 7]
    assert alone == behind == [PIECE_ID_BASE * k + 7 for k in range(1, 6)]


def test_robots_that_heard_orders_in_other_batches_hold_the_same_items():
    inst, d = world(tasks=6)
    tasks = [replace(t, request=t.request * 8) for t in inst.tasks]  # decomposed
    one = SwarmMember(inst.agents[0], inst.agents, d)
    two = SwarmMember(inst.agents[1], inst.agents, d, SwarmConfig(algorithm="cbba"))
    three = SwarmMember(inst.agents[2], inst.agents, d, SwarmConfig(algorithm="cbba"))
    one.on_tasks(tasks, 0.0)
    two.on_tasks(tasks, 0.0)
    for t in reversed(tasks):
        three.on_tasks([t], 0.0)
    assert set(one.items.tasks) == set(two.items.tasks) == set(three.items.tasks)
    assert set(two.core.items) == set(three.core.items)


def exchange(members, now):
    from gcbha.agents.core import ConsensusState

    states = {m.id: m.state() for m in members}
    for m in members:
        for src, st in states.items():
            if src != m.id:
                m.on_state(src, 0, ConsensusState.of(src, st.winners, st.stamps, st.final), [], now)


def test_two_robots_settle_on_the_same_winners_and_commit():
    inst, d = world(agents=2, tasks=4)
    members = [SwarmMember(a, inst.agents, d) for a in inst.agents]
    for m in members:
        m.on_tasks(list(inst.tasks), 0.0)
    commits = {}
    t = 0.0
    while t < 30 and len(commits) < 2:
        t += 0.5
        for m in members:
            c = m.step(t).commit
            if c is not None:
                commits[m.id] = c
        exchange(members, t)
    assert members[0].views() == members[1].views()
    winners = set(members[0].views().values())
    assert set(commits) == winners and all(m.status == EXECUTING for m in members
                                            if m.id in winners)
    for rid, c in commits.items():  # each serves what it won, pickups before deliveries
        kinds = [p.kind for p in c.route]
        assert kinds.count("pickup") == kinds.count("delivery") > 0


def test_an_older_incarnation_is_ignored_and_a_newer_one_replaces_it():
    from gcbha.agents.core import ConsensusState

    inst, d = world()
    me = SwarmMember(inst.agents[0], inst.agents, d)
    stamps = np.zeros(3)
    me.on_state(1, 2, ConsensusState.of(1, {}, stamps), [], 1.0)
    me.on_state(1, 1, ConsensusState.of(1, {}, stamps), [], 2.0)
    assert me.liveness.peers[1].inc == 2 and me.liveness.peers[1].heard == 1.0
    me.on_state(1, 3, ConsensusState.of(1, {}, stamps), [], 3.0)
    assert me.liveness.peers[1].inc == 3


def test_missing_states_are_counted_and_turn_relaying_on():
    inst, d = world()
    me = SwarmMember(inst.agents[0], inst.agents, d)
    for seq in (1, 2, 5, 6):
        me.liveness.count_state(1, 0, seq)
    assert (me.liveness.states_heard, me.liveness.states_missed) == (4, 2)
    me.liveness.count_state(1, 0, 3)  # late, out of order: no longer missing
    me.liveness.count_state(1, 0, 6)  # a repeat of the newest counts nothing
    assert (me.liveness.states_heard, me.liveness.states_missed) == (5, 1)
    assert me.liveness.relaying()  # 1 in 6 is more than 2 %
    quiet = SwarmMember(inst.agents[0], inst.agents, d, SwarmConfig(relay="off"))
    quiet.liveness.count_state(1, 0, 1)
    quiet.liveness.count_state(1, 0, 9)
    assert not quiet.liveness.relaying()


def test_a_dead_member_loses_what_it_held_and_is_not_waited_for():
    inst, d = world(agents=3, tasks=3)
    me = SwarmMember(inst.agents[0], inst.agents, d)
    me.on_tasks(list(inst.tasks), 0.0)
    t = 0.0
    while t < 3 * me.config.dead_after:  # nobody ever speaks: both peers die
        t += 1.0
        me.step(t)
    assert set(me.liveness.dead) == {1, 2} and me.alive() == []


def test_a_withdrawn_token_is_a_death_only_when_the_rest_is_heard_but_not_it():
    inst, d = world(agents=6, tasks=2)
    member = SwarmMember(inst.agents[0], inst.agents, d)
    member.liveness.peers.update({m: Peer(0, 1.0) for m in range(1, 6)})
    lost = 2.0
    assert member.token_verdict(3, 0, lost) == "unknown"
    member.liveness.peers[1].heard = member.liveness.peers[2].heard = 2.5
    assert member.token_verdict(3, 0, lost) == "dead"
    assert member.token_verdict(3, 1, lost) == "moot"
    member.liveness.peers[3].heard = 2.1
    assert member.token_verdict(3, 0, lost) == "alive"


def test_a_delivery_heard_after_its_robot_was_declared_dead_is_credited_back():
    """Robots that hear of a delivery and of its robot's death in different orders, or
    only second-hand, end with the same winner for it: the deliverer."""
    from gcbha.agents.core import ConsensusState

    inst, d = world(agents=4, tasks=6)
    members = [SwarmMember(a, inst.agents, d) for a in inst.agents]
    for m in members:
        m.on_tasks(list(inst.tasks), 0.0)
    commits = settle(members, until=30.0)
    x = next(r for r, cs in commits.items() if cs)
    j = commits[x][0].items[0]
    task = next(iter(members[0].core.items[j].real_tasks())).id
    first, late, far = [m for m in members if m.id != x]
    t = 31.0
    first.on_delivered(task, x, t)  # the report, then the death
    first.declare_dead(x, 0, t)
    late.declare_dead(x, 0, t)  # the death, then the report
    assert late.views().get(j) != x
    late.on_delivered(task, x, t)
    far.declare_dead(x, 0, t)  # the death, and the report never came
    assert (first.relayed(), late.relayed(), far.relayed()) == ([(task, x)], [(task, x)], [])
    st = first.state()
    far.on_state(first.id, 0, ConsensusState.of(first.id, st.winners, st.stamps, st.final), [],
                 t, relayed=first.relayed())
    assert first.views()[j] == late.views()[j] == far.views()[j] == x
    assert j in first.core.final and j in late.core.final and j in far.core.final


def settle(members, until=40.0):
    """Step and exchange states until `until`; every commit per robot, in order."""
    commits: dict[int, list] = {m.id: [] for m in members}
    t = 0.0
    while t < until:
        t += 0.5
        for m in members:
            c = m.step(t).commit
            if c is not None:
                commits[m.id].append(c)
        exchange(members, t)
    return commits


def test_a_multi_trip_route_is_committed_and_bidding_goes_on_among_its_unbegun_trips():
    inst, d = world(agents=2, tasks=8)
    members = [SwarmMember(a, inst.agents, d, SwarmConfig(algorithm="cbba")) for a in inst.agents]
    for m in members:
        m.on_tasks(list(inst.tasks), 0.0)
    commits = settle(members)
    assert members[0].views() == members[1].views()
    first = [c for cs in commits.values() for c in cs[:1]]
    assert any(len(c.items) > 1 for c in first)  # several trips in one commitment
    for m in members:
        if commits[m.id]:
            trips = [j for c in commits[m.id] for j in c.items]
            assert m.status == EXECUTING
            # nothing picked up yet: bidding goes on from where the robot stands, and
            # the committed trips stay on the path, fixed, on time from there
            assert m.core.start.pos == m.agent.pos
            assert sorted(m.core.path) == sorted(trips) and m.core.fixed == set(trips)
            assert not m.core.bundle
            assert m.core.scorer.path_score(m.core.path_tasks(), m.core.start) is not None


def test_a_later_order_is_won_while_the_robot_drives():
    inst, d = world(agents=2, tasks=8)
    first, later = list(inst.tasks[:6]), [replace(t, t_start=t.t_start + 400.0,
                                                   t_end=t.t_end + 400.0)
                                          for t in inst.tasks[6:]]
    members = [SwarmMember(a, inst.agents, d, SwarmConfig(algorithm="cbba")) for a in inst.agents]
    for m in members:
        m.on_tasks(first, 0.0)
    settle(members)
    assert any(m.status == EXECUTING for m in members)
    for m in members:
        m.on_tasks(later, 40.0)
    commits = settle(members, 80.0)
    won = {j for cs in commits.values() for c in cs for j in c.items}
    assert won and won <= {p.id for p in pieces(later, inst.agents)}
    assert members[0].views() == members[1].views()


def test_a_bundle_that_no_longer_fits_from_the_expected_end_is_given_up():
    from gcbha.agents.score import Stop

    inst, d = world(agents=1, tasks=4)
    me = SwarmMember(inst.agents[0], inst.agents, d, SwarmConfig(algorithm="cbba"))
    me.on_tasks(list(inst.tasks), 0.0)
    me.step(0.5)
    assert me.core.bundle
    held = list(me.core.bundle)
    me.expect(Stop(me.core.start.pos, me.core.start.time + 0.5), 1.0)  # a little later: kept
    assert me.core.bundle == held
    me.expect(Stop(me.core.start.pos, 10_000.0), 2.0)  # far too late for any of them
    assert not me.core.bundle and not any(w == me.id for w in me.core.z.values())
    assert me.speak(2.0).send  # said at once


def test_groups_no_robot_could_carry_whole_are_auctioned_as_their_members():
    inst, d = world(seed=100, agents=20, tasks=40)
    me = SwarmMember(inst.agents[0], inst.agents, d)
    me.on_tasks(list(inst.tasks), 0.0)
    from gcbha.agents.score import Scorer, Stop

    for item in me.core.items.values():
        if item.members:  # a group kept whole: some robot can carry it on time
            assert any(Scorer(a, d, me.config.lam, "carry").visit(item, Stop(a.pos, 0.0))
                       for a in inst.agents)
    real = {t.id for item in me.core.items.values() for t in item.real_tasks()}
    assert real == set(me.items.tasks)  # every piece is in the auction, once
    assert sum(len(item.real_tasks()) for item in me.core.items.values()) == len(real)


def test_a_group_the_settled_swarm_left_unwon_is_auctioned_member_by_member():
    from gcbha.agents.core import ConsensusState
    from gcbha.agents.pieces import GROUP_ID_BASE
    from gcbha.agents.tasks import make_group

    inst, d = world(agents=2, tasks=2)
    general = [replace(a, cargo=("general",)) for a in inst.agents]
    members = [replace(t, cargo="special") for t in inst.tasks]  # nobody carries them
    gid = GROUP_ID_BASE + min(t.id for t in members)
    one, two = (SwarmMember(a, general, d) for a in general)
    for m in (one, two):
        m.items.tasks.update({t.id: t for t in members})
        m.core.add_items([make_group(gid, members, inst.grid)])
    t = 0.0
    while t < 10 and gid in one.core.items:
        t += 0.5  # (one hears nobody: it settles on its own view)
        assert one.step(t).commit is None  # nothing won, nothing to commit
    assert gid not in one.core.items and one.items.split == {gid}
    assert {t.id for t in members} <= set(one.core.items)
    assert one.message()["split"] == [gid]
    # a robot that settled on another view splits it on hearing so
    st = one.state()
    two.on_state(one.id, 0, ConsensusState.of(one.id, st.winners, st.stamps, st.final), [], t,
                 sorted(one.items.split))
    assert gid not in two.core.items and two.items.split == {gid}
    # a group already committed is never split
    three = SwarmMember(general[1], general, d)
    three.items.tasks.update({t.id: t for t in members})
    three.core.add_items([make_group(gid, members, inst.grid)])
    three.core.final[gid] = three.id
    three.on_state(one.id, 0, ConsensusState.of(one.id, st.winners, st.stamps, st.final), [], t,
                   [gid])
    assert gid in three.core.items and not three.items.split


def test_a_piece_handed_back_is_auctioned_again_by_every_robot_but_its_last_holder():
    """A robot that will deliver a committed piece late hands it back: it becomes a new item
    (its id derived from the piece and the item it was committed as), listed in the robot's
    states; another robot auctions it on hearing so and wins it, the robot that gave it up
    never bids on it."""
    from gcbha.agents.core import ConsensusState
    from gcbha.agents.pieces import HANDED_ID_BASE

    inst, d = world(agents=2, tasks=1)
    one, two = (SwarmMember(a, inst.agents, d, SwarmConfig(algorithm="cbba"))
                for a in inst.agents)
    piece = inst.tasks[0]
    for m in (one, two):
        m.on_tasks([piece], 0.0)
    one.core.final[piece.id] = one.id  # one committed to it
    one.core._set(piece.id, one.id, 1.0)
    one.hand_back([piece], 1.0)
    new = HANDED_ID_BASE + piece.id
    assert one.items.handed == {new} and new in one.core.items and new in one.core.declined
    assert one.message()["handed"] == [new]
    one.step(1.5)
    assert new not in one.core.bundle
    st = one.state()
    two.on_state(one.id, 0, ConsensusState.of(one.id, st.winners, st.stamps, st.final), [], 2.0,
                 handed=[new])
    assert list(two.core.items[new].real_tasks()) == [piece]
    two.step(2.5)
    assert new in two.core.bundle


def test_online_robots_that_missed_a_release_still_group_the_orders_alike():
    """Online, a robot that missed the announcement of one release hears its orders with the
    next release's: grouping by release, it auctions the same groups and pieces as a robot
    that heard each release on its own (grouping whatever one announcement brought, the
    two held different items, and neither could settle them)."""
    inst, d = world(agents=4, tasks=12)
    tasks = [replace(t, t_start=0.0 if n % 2 else 5.0, t_end=t.t_end + 5.0)
             for n, t in enumerate(inst.tasks)]
    first = [t for t in tasks if t.t_start == 0.0]

    def items(online: bool) -> tuple[set, set]:
        cfg = SwarmConfig(request_group=400.0, online=online)
        both, apart = (SwarmMember(a, inst.agents, d, cfg) for a in inst.agents[:2])
        both.on_tasks(tasks, 5.0)  # (missed the release at 0)
        apart.on_tasks(first, 0.0)
        apart.on_tasks(tasks, 5.0)
        return set(both.core.items), set(apart.core.items)

    both, apart = items(online=True)
    assert both == apart
    both, apart = items(online=False)
    assert both != apart  # (what grouping per announcement made of it)


def _cut_off_and_committed(tasks=4):
    """Two robots each declared the other dead (a partition longer than dead-after) and each
    committed every order on its own side."""
    inst, d = world(agents=2, tasks=tasks)
    a, b = (SwarmMember(r, inst.agents, d, SwarmConfig(algorithm="cbba")) for r in inst.agents)
    for m, other in ((a, b), (b, a)):
        m.on_tasks(list(inst.tasks), 0.0)
        m.declare_dead(other.id, 0, 0.0)
    now = 0.0
    while not (a.doubles.mine and b.doubles.mine) and now < 20:
        now += 0.5
        for m in (a, b):
            m.step(now)
    assert a.doubles.mine & b.doubles.mine, "the test needs a piece committed on both sides"
    return a, b, now


def _heal(members, now):
    """Two rounds of states; the pieces each robot gave up meanwhile."""
    from gcbha.agents.core import ConsensusState

    given_up = {m.id: [] for m in members}
    for _ in range(2):  # (the second round: what each adopted, said back)
        states = {m.id: (m.state(), sorted(m.doubles.carrying)) for m in members}
        for m in members:
            for src, (st, carrying) in states.items():
                if src != m.id:
                    m.on_state(src, 0, ConsensusState.of(src, st.winners, st.stamps, st.final), [],
                               now, carrying=carrying)
            given_up[m.id] += m.step(now).give_up
    return given_up


def test_a_piece_committed_on_both_sides_of_a_healed_partition_is_kept_by_one_robot():
    """After the heal each robot hears the other's commitments: every piece both committed
    is given up by the higher id alone, and the two end with the same finals."""
    a, b, now = _cut_off_and_committed()
    both = a.doubles.mine & b.doubles.mine
    given_up = _heal([a, b], now + 1)
    assert set(given_up[b.id]) == both and not given_up[a.id]
    assert both <= a.doubles.mine and not both & b.doubles.mine
    assert a.core.final == b.core.final


def test_the_robot_carrying_a_doubly_committed_piece_keeps_it():
    a, b, now = _cut_off_and_committed()
    carried = min(a.doubles.mine & b.doubles.mine)
    b.reached(carried, "pickup", now)
    given_up = _heal([a, b], now + 1)
    assert carried in given_up[a.id]
    assert carried not in given_up[b.id] and carried in b.doubles.mine


def test_a_piece_is_carried_from_its_pickup_to_its_delivery_and_then_credited():
    a, _, now = _cut_off_and_committed()
    piece = min(a.doubles.mine)
    a.reached(piece, "pickup", now)
    assert a.doubles.carrying == {piece} and piece not in a.delivered
    a.reached(piece, "delivery", now + 1)
    assert not a.doubles.carrying and a.delivered[piece] == a.id and piece not in a.doubles.mine


from gcbha.agents.score import Stop  # noqa: E402


def _alone(*orders):
    """One robot on an open 40 x 20 grid that heard `orders` at 0 and committed them."""
    from gcbha.scenarios.grid import GridMap
    from gcbha.scenarios.model import Agent

    d = make_estimator("exact", GridMap(np.zeros((20, 40), dtype=bool)))
    robot = Agent(0, (0, 0), capacity=100.0)
    me = SwarmMember(robot, [robot], d, SwarmConfig(algorithm="cbba"))
    me.on_tasks(list(orders), 0.0)
    return me, _commit_by(me, 0.0)


def _commit_by(me, t):
    """Step the robot from `t` until it commits; the commitment and the time."""
    for n in range(100):
        now = t + 0.1 * n
        got = me.step(now).commit
        if got is not None:
            return got, now
    raise AssertionError("nothing committed")


def _order(tid, pickup, delivery, t_start=0.0, t_end=1000.0):
    from gcbha.scenarios.model import Task

    return Task(tid, pickup, delivery, t_start, t_end, 10.0, value=10.0)


def test_a_new_order_goes_in_before_a_committed_trip_not_yet_begun_where_it_stays_on_time():
    a, c = _order(1, (1, 0), (2, 0)), _order(3, (30, 0), (31, 0))
    me, (first, t) = _alone(a, c)
    assert [p.task.id for p in first.route] == [1, 1, 3, 3] and first.order is None
    me.reached(1, "pickup", 1.0)
    # a's trip is under way: bidding goes on from its end, c stays on the path, fixed
    assert me.core.start == Stop((2, 0), 2.0) and me.core.path == [3] and me.core.fixed == {3}
    b = _order(2, (3, 0), (4, 0), t_start=3.0)  # on the way to c
    me.on_tasks([b], t)
    new, _ = _commit_by(me, t)
    assert [p.task.id for p in new.route] == [2, 2]
    # the drive is told the new order of the route ahead: b, then c, each on time
    assert [(p.task.id, p.kind) for p in new.order] == \
        [(2, "pickup"), (2, "delivery"), (3, "pickup"), (3, "delivery")]
    assert all(p.eta <= p.task.t_end for p in new.order)
    assert me.core.path == [2, 3] and me.core.fixed == {2, 3} and not me.core.bundle


def test_a_new_order_never_makes_a_committed_trip_late():
    a = _order(1, (1, 0), (2, 0))
    c = _order(3, (30, 0), (31, 0), t_end=33.0)  # on time only if served next
    me, (first, t) = _alone(a, c)
    me.reached(1, "pickup", 1.0)
    assert me.core.fixed == {3}
    b = _order(2, (2, 10), (2, 12), t_start=3.0)  # a detour before c would make c late
    me.on_tasks([b], t)
    new, _ = _commit_by(me, t)
    assert new.order is None  # at the end of the route, after c
    c_done = next(p.eta for p in first.route if p.task.id == 3 and p.kind == "delivery")
    assert c_done <= c.t_end and all(p.eta > c_done for p in new.route)


def test_a_committed_trip_is_fixed_on_the_path_until_its_pickup():
    a, c = _order(1, (1, 0), (2, 0)), _order(3, (30, 0), (31, 0))
    me, (first, t) = _alone(a, c)
    # nothing picked up: both trips stay on the path, bid around from where the robot stands
    assert me.core.path == [1, 3] and me.core.fixed == {1, 3}
    me.at((1, 0), 1.0)
    assert me.core.start == Stop((1, 0), 1.0)
    me.reached(1, "pickup", 1.0)
    me.reached(1, "delivery", 2.0)
    assert me.core.path == [3] and me.core.start == Stop((2, 0), 2.0)
    me.reached(3, "pickup", 30.0)
    # c is under way now: off the path, and bidding goes on from where it ends
    assert me.core.path == [] and not me.core.fixed
    assert me.core.start == Stop((31, 0), 31.0)
