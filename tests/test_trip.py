"""The trip executor (agents/trip.py), sans-IO: segments, departure, earliness, holds."""
from __future__ import annotations

from gcbha.agents.tasks import RoutePoint
from gcbha.agents.trip import Trip
from gcbha.scenarios.model import Agent, Task
from routes import manhattan, route, task


def trip(points, home=(0, 0), speed=1, size=1):
    return Trip(Agent(1, home, speed=speed, size=size), home, manhattan, list(points))


def test_segments_end_at_the_last_delivery_of_a_run_and_the_last_goes_home():
    a, b = task(1, (2, 0), (4, 0)), task(2, (6, 0), (8, 0), t_end=50.0)
    c = task(3, (9, 0), (9, 5), t_start=40.0)
    tr = trip(route(a, b))
    seg = tr.segment((0, 0))
    assert [(p.task.id, p.kind) for p in seg.points] == [(1, "pickup"), (1, "delivery")] \
        and not seg.last
    assert seg.cells == [(2, 0), (4, 0)] and seg.deadline == 100.0
    reached, hold = tr.reach((2, 0), 1.0, list(seg.points))
    assert [p.kind for p in reached] == ["pickup"] and hold == 0.0
    tr.reach((4, 0), 2.0, tr.targets[:1])
    seg = tr.segment((5, 1))  # (where the planner's siding left it)
    assert seg.last and seg.cells == [(6, 0), (8, 0), (0, 0)] and seg.deadline == 50.0
    # deliveries in a row stay in one segment; a later pickup's start does not hold it back
    both = trip([RoutePoint(a, "pickup", a.pickup, 0.0), RoutePoint(b, "pickup", b.pickup, 0.0),
                 RoutePoint(a, "delivery", a.delivery, 0.0),
                 RoutePoint(b, "delivery", b.delivery, 0.0), *route(c)])
    seg = both.segment((0, 0))
    assert seg.cells == [(2, 0), (6, 0), (4, 0), (8, 0)]
    assert both.departure((0, 0), seg) == 0.0


def test_home_with_nothing_left_is_the_end_and_off_home_goes_home():
    assert trip([]).segment((0, 0)) is None
    seg = trip([]).segment((3, 3))
    assert seg.cells == [(0, 0)] and seg.last and seg.deadline is None


def test_departure_is_late_enough_to_reach_no_pickup_before_its_start():
    a = task(1, (5, 0), (6, 0), t_start=20.0)
    tr = trip(route(a))
    assert tr.departure((0, 0), tr.segment((0, 0))) == 15.0  # 5 cells at speed 1
    fast = trip(route(a), speed=5)
    assert fast.departure((0, 0), fast.segment((0, 0))) == 19.0
    early = task(2, (5, 0), (6, 0), t_start=2.0)
    tr = trip(route(early))
    assert tr.departure((0, 0), tr.segment((0, 0))) == 0.0  # no need to wait


def test_earliness_finds_the_first_pickup_a_path_reaches_too_early():
    a = task(1, (2, 0), (3, 0), t_start=10.0)
    tr = trip(route(a))
    seg = tr.segment((0, 0))
    moves = [(0, 0, 0, 1, 1, 0), (1, 1, 0, 2, 2, 0), (2, 2, 0, 3, 3, 0)]
    assert tr.earliness(moves, 1.0, seg) == 8.0  # at the pickup at 2, it starts at 10
    assert tr.earliness(moves, 5.0, seg) == 0.0  # ticks of 5: there at 10, in time


def test_a_pickup_reached_early_holds_the_robot_until_it_starts():
    a = task(1, (2, 0), (3, 0), t_start=10.0)
    tr = trip(route(a))
    goal = list(tr.segment((0, 0)).points)
    reached, hold = tr.reach((2, 0), 4.0, goal)
    assert reached == [] and hold == 10.0 and len(tr.targets) == 2  # nothing served yet
    assert tr.held_on_pickup((2, 0), tr.segment((2, 0)), hold)
    assert not tr.held_on_pickup((1, 0), tr.segment((1, 0)), hold)
    reached, hold = tr.reach((2, 0), 10.0, goal)
    assert [p.kind for p in reached] == ["pickup"] and hold == 0.0


def test_a_large_robot_reaches_what_its_footprint_covers():
    a = task(1, (3, 1), (9, 9))
    tr = trip(route(a), size=2)
    reached, _ = tr.reach((2, 0), 0.0, list(tr.segment((0, 0)).points))
    assert [p.kind for p in reached] == ["pickup"]


def test_giving_up_and_abandoning_empty_the_trip():
    a, b = task(1, (2, 0), (4, 0)), task(2, (6, 0), (8, 0))
    tr = trip(route(a, b))
    goal = list(tr.segment((0, 0)).points)
    assert [p.task.id for p in tr.give_up(goal)] == [1, 1] and goal == []
    assert [(p.task.id, p.kind) for p in tr.targets] == [(2, "pickup"), (2, "delivery")]
    assert [p.task.id for p in tr.abandon()] == [2, 2] and tr.targets == []


def test_expected_times_follow_the_planned_path_then_the_bound():
    a, b = task(1, (2, 0), (4, 0)), task(2, (6, 0), (8, 0), t_start=30.0)
    tr = trip(route(a, b))
    seg = tr.segment((0, 0))  # a's pickup and delivery
    moves = [(2 * n, n, 0, 2 * n + 2, n + 1, 0) for n in range(6)]  # tick 0.5: a cell a unit
    times = tr.expected(moves, 0.5, seg, 0.0)
    assert [(p.task.id, p.kind, p.pos) for p in times] == \
        [(p.task.id, p.kind, p.pos) for p in tr.targets]
    assert [p.eta for p in times[:2]] == [2.0, 4.0]  # along the path: a cell a unit
    assert times[-1].eta == 30.0 + 2.0  # b picked up at its start, then 2 cells
    assert tr.expected(moves[:3], 0.5, seg, 0.0) == []  # the path falls short
    assert tr.expected([], 1.0, trip([]).segment((3, 3)), 0.0) == []


def test_a_long_wait_on_a_served_station_is_spent_at_home():
    a, b = task(1, (2, 0), (4, 0)), task(2, (6, 0), (8, 0), t_start=200.0)
    tr = trip(route(a, b))
    for pos in ((2, 0), (4, 0)):
        tr.reach(pos, 1.0, [tr.targets[0]])
    seg = tr.segment((4, 0))
    assert tr.wait_away((4, 0), 10.0, seg)  # 4 cells from home, ~190 to wait
    assert not tr.wait_away((4, 0), 190.0, seg)  # leaving soon: it waits where it is
    assert not tr.wait_away((3, 3), 10.0, seg)  # not on a cell of its route: no need


def test_a_new_path_is_taken_up_where_the_walk_stands_when_a_move_departs():
    """The switch point is the start of the first move departing at or after the time asked
    (waits are moves too); a path that departs no move so late has none."""
    moves = [(0, 0, 0, 2, 1, 0), (2, 1, 0, 6, 1, 0), (6, 1, 0, 8, 2, 0)]  # a wait at (1, 0)
    t = trip([])
    assert t.switch_point(moves, 0.5, 0.0) == ((0, 0), 0.0)
    assert t.switch_point(moves, 0.5, 0.2) == ((1, 0), 1.0)  # after the move under way
    assert t.switch_point(moves, 0.5, 1.0) == ((1, 0), 1.0)
    assert t.switch_point(moves, 0.5, 1.5) == ((1, 0), 3.0)  # at the end of the wait
    assert t.switch_point(moves, 0.5, 3.5) is None


def test_a_robot_told_to_replan_stops_ahead_short_of_the_robot_in_the_way():
    """Told at `now` that its path meets a robot in the way at `due`, a robot walks on to a
    switch point no earlier than the lead the planner needs, left before `due` and before
    the walk's next point (the new path is asked for the points still ahead); with no such
    point it stops at once (None)."""
    a = task(1, (6, 0), (6, 3))
    moves = [(2 * k, k, 0, 2 * k + 2, k + 1, 0) for k in range(6)]  # (0, 0) -> (6, 0)
    t = trip(route(a))
    goal = list(t.targets)
    assert t.stop_point(moves, 0.5, goal, 0.0, 1.0, due=5.0) == ((1, 0), 1.0)
    assert t.stop_point(moves, 0.5, goal, 0.0, 2.0, due=5.0) == ((2, 0), 2.0)
    # left before `due`: the switch at (4, 0) leaves at 4.0, and the robot in the way is
    # met at 4.0 (a switch there would stand on the cell as it comes)
    assert t.stop_point(moves, 0.5, goal, 0.0, 3.5, due=4.0) is None
    assert t.stop_point(moves, 0.5, goal, 0.0, 3.5, due=4.5) == ((4, 0), 4.0)
    # the pickup at (6, 0) is reached at 6.0: the last switch before it leaves (5, 0) at 5.0
    assert t.stop_point(moves, 0.5, goal, 0.0, 4.5, due=9.0) == ((5, 0), 5.0)
    assert t.stop_point(moves, 0.5, goal, 0.0, 5.5, due=9.0) is None
    # a cell of the next point passed before now is not where it is reached: the way back
    back = moves + [(12 + 2 * k, 6 - k, 0, 14 + 2 * k, 5 - k, 0) for k in range(4)]
    on_back = [RoutePoint(a, "delivery", (2, 0), 0.0)]
    assert t.stop_point(back, 0.5, on_back, 3.0, 3.5, due=20.0) == ((4, 0), 4.0)
    assert t.stop_point(back, 0.5, on_back, 3.0, 8.5, due=20.0) == ((3, 0), 9.0)  # (at 10.0)


def test_pieces_a_later_segment_cannot_make_in_time_are_given_up():
    """The planned path of the first segment ends later than hoped: the lower bound on
    travel after it says the third piece's delivery comes after its deadline, so it leaves
    the trip (to be handed back); the second, still on time, stays, and so does the first,
    whose path is already planned."""
    a, b = task(1, (2, 0), (4, 0), t_end=5.0), task(2, (6, 0), (8, 0), t_end=40.0)
    c = task(3, (9, 0), (12, 0), t_end=18.0)
    tr = trip(route(a, b, c))
    seg = tr.segment((0, 0))
    moves = [(0, 0, 0, 1, 1, 0), (1, 1, 0, 2, 2, 0), (9, 2, 0, 10, 3, 0), (10, 3, 0, 11, 4, 0)]
    assert [t.id for t in tr.doomed(moves, 1.0, seg, 0.0)] == [3]  # at (4, 0) at 11, (12, 0) 8 on
    assert [p.task.id for p in tr.targets] == [1, 1, 2, 2]
    assert tr.doomed(moves, 1.0, seg, 0.0) == []
    assert tr.expected(moves, 1.0, seg, 0.0)[-1].eta == 11.0 + 4


def test_a_piece_on_board_is_never_given_up():
    """Piece b was picked up in an earlier segment and is delivered two segments on: however
    late, the robot carries it and delivers it; only a piece not yet picked up is given up."""
    a, b = task(1, (2, 0), (4, 0)), task(2, (3, 0), (30, 0), t_end=5.0)
    c, d = task(3, (5, 0), (6, 0)), task(4, (7, 0), (8, 0), t_end=5.0)
    pts = [RoutePoint(a, "pickup", a.pickup, 0.0), RoutePoint(b, "pickup", b.pickup, 0.0),
           RoutePoint(a, "delivery", a.delivery, 0.0), RoutePoint(c, "pickup", c.pickup, 0.0),
           RoutePoint(c, "delivery", c.delivery, 0.0), RoutePoint(d, "pickup", d.pickup, 0.0),
           RoutePoint(b, "delivery", b.delivery, 0.0), RoutePoint(d, "delivery", d.delivery, 0.0)]
    tr = trip(pts)
    for x in (2, 3, 4):
        tr.reach((x, 0), float(x), tr.targets[:1])
    seg = tr.segment((4, 0))
    assert [(p.task.id, p.kind) for p in seg.points] == [(3, "pickup"), (3, "delivery")]
    moves = [(4, 4, 0, 5, 5, 0), (5, 5, 0, 6, 6, 0)]
    assert [t.id for t in tr.doomed(moves, 1.0, seg, 4.0)] == [4]
    assert [p.task.id for p in tr.targets] == [3, 3, 2]


def test_a_piece_given_up_is_passed_by_on_the_walk_and_left_out_of_the_next_segment():
    """Given up to another robot while the walk to it is under way: the robot reaches its
    other points without stopping at the given-up one, and the next segment leaves it out."""
    a, b = task(1, (2, 0), (4, 0)), task(2, (3, 0), (6, 0))
    tr = trip([RoutePoint(a, "pickup", a.pickup, 0.0), RoutePoint(b, "pickup", b.pickup, 0.0),
               RoutePoint(a, "delivery", a.delivery, 0.0),
               RoutePoint(b, "delivery", b.delivery, 0.0)])
    goal = list(tr.segment((0, 0)).points)
    tr.skip.add(1)
    reached, _ = tr.reach((2, 0), 1.0, goal)  # (on a's pickup: passed by)
    assert reached == [] and [p.task.id for p in goal] == [2, 1, 2]
    reached, _ = tr.reach((3, 0), 2.0, goal)
    assert [(p.task.id, p.kind) for p in reached] == [(2, "pickup")]
    left = [p for p in goal if p.task.id == 2]
    assert tr.give_up(goal) == left  # (the path ended short: what is left, less a's)
    tr.targets = [RoutePoint(b, "delivery", b.delivery, 0.0),
                  RoutePoint(a, "delivery", a.delivery, 0.0)]
    assert [p.task.id for p in tr.segment((3, 0)).points] == [2]


def test_a_point_the_trip_let_go_of_while_the_walk_was_under_way_is_passed_by():
    """A point of the walk's goal that left the trip meanwhile (its piece handed back, or
    a next segment laid out without it) is passed by, not reached: nothing is picked up
    that the trip no longer holds, and the walk goes on to the points that are still its."""
    a, b = task(1, (2, 0), (4, 0)), task(2, (3, 0), (6, 0))
    tr = trip([RoutePoint(a, "pickup", a.pickup, 0.0), RoutePoint(b, "pickup", b.pickup, 0.0),
               RoutePoint(a, "delivery", a.delivery, 0.0),
               RoutePoint(b, "delivery", b.delivery, 0.0)])
    goal = list(tr.segment((0, 0)).points)
    tr.targets = [p for p in tr.targets if p.task.id != 1]  # (segment() after a give-up)
    reached, _ = tr.reach((2, 0), 1.0, goal)
    assert reached == [] and [p.task.id for p in goal] == [2, 1, 2]
    reached, _ = tr.reach((3, 0), 2.0, goal)
    assert [(p.task.id, p.kind) for p in reached] == [(2, "pickup")]
    assert (2, 0) not in tr.served


def test_a_new_order_of_the_trips_ahead_leaves_the_segment_under_way_first():
    a, b, c, n = (task(1, (2, 0), (4, 0)), task(2, (5, 0), (6, 0)), task(3, (7, 0), (8, 0)),
                  task(4, (9, 0), (9, 1)))
    tr = trip(route(a, b, c))
    tr.targets.remove(tr.targets[-1])  # (c delivered meanwhile, say: it is not brought back)
    kept = list(tr.targets)
    order = [RoutePoint(p.task, p.kind, p.pos, 50.0) for p in route(n, c, b)]  # new times
    tr.reorder(order, route(n), begun={1})
    assert all(any(p is q for q in tr.targets) for p in kept)  # the same points, not copies
    # a's segment first; then c's pickup, which the new order names, in that order
    assert [(p.task.id, p.kind) for p in tr.targets] == [
        (1, "pickup"), (1, "delivery"), (4, "pickup"), (4, "delivery"), (3, "pickup"),
        (2, "pickup"), (2, "delivery")]
    tr.reorder(route(n), [], begun={1})  # points the order does not name stay before it
    assert [p.task.id for p in tr.targets] == [1, 1, 3, 2, 2, 4, 4]
