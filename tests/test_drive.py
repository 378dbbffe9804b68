"""The drive (agents/drive.py), sans-IO: departures, holds, waits away from a station, replans
cut short at once or ahead, paths taken up ahead on a route that grew, hand-backs; each driven
by events, its effects asserted, with no loop or transport."""
from __future__ import annotations

import pytest

from gcbha.agents.drive import Drive, TripSteps
from gcbha.agents.drive_effects import (Acknowledge, Arrive, AskAhead, AwaitAhead,
                                        CancelAhead, Done, ExpectFree, HandBack, NoPath,
                                        PathArrived, Reached, RequestPath, Sleep, StartTrip,
                                        StopNow, TripDone)
from gcbha.agents.executed import EventKind, Executed, ExecutedEvent
from gcbha.agents.score import Stop
from gcbha.agents.tasks import RoutePoint
from gcbha.scenarios.model import Agent, Task
from routes import manhattan, route, task

HOME = (0, 0)


def path(cells, t0=0.0):
    """Moves (tick 1) through `cells`, one a tick from `t0` (a cell repeated: a wait)."""
    return [(t0 + n, *a, t0 + n + 1, *b) for n, (a, b) in enumerate(zip(cells, cells[1:]))]


def line(x0, x1, y=0):
    step = 1 if x1 >= x0 else -1
    return [(x, y) for x in range(x0, x1 + step, step)]


def drive(pos=HOME, home=HOME):
    return Drive(Agent(1, pos), home, manhattan, Executed())


class Run:
    """A trip's steps, answered as a shell would: `now` follows the sleeps."""

    def __init__(self, d: Drive, points, now=0.0):
        self.d, self.now = d, now
        self.steps: TripSteps = d.start(points, now)
        self.effect = self.steps.send(Done(), now)
        self.seen: list = []

    def send(self, event=Done(), now=None):
        if now is not None:
            self.now = now
        self.seen.append(self.effect)
        self.effect = self.steps.send(event, self.now)
        return self.effect

    def path(self, moves, now=None):
        return self.send(PathArrived(moves, 1.0), now)

    def on(self, *until):
        """Answer sleeps, arrivals, points reached and expectations, until an effect of
        another kind (or, with `until`, one of those kinds)."""
        stop = until or (RequestPath, AwaitAhead, AskAhead, CancelAhead, Acknowledge,
                         HandBack, TripDone)
        while not isinstance(self.effect, stop):
            e = self.effect
            self.send(Done(), max(self.now, e.until) if isinstance(e, (Sleep, Arrive)) else None)
        return self.effect

    def reached(self):
        return [(e.task, e.kind, e.t, e.pickup_t) for e in self.seen if isinstance(e, Reached)]


def test_a_robot_leaves_no_earlier_than_its_pickup_allows_and_reports_what_it_reaches():
    a = task(1, (2, 0), (4, 0), t_start=5.0)
    d = drive()
    run = Run(d, route(a))
    assert run.effect == Sleep(3.0)  # 2 cells at speed 1 before t_start 5
    assert run.send(now=3.0) == RequestPath([(2, 0), (4, 0), HOME], 0.0, 100.0)
    moves = path(line(0, 4) + line(3, 0), t0=3.0)
    assert run.path(moves).free == Stop((4, 0), 7.0)
    assert run.send() == Arrive(4.0)
    assert run.on() == TripDone(HOME)
    assert run.reached() == [(1, "pickup", 5.0, None), (1, "delivery", 7.0, 5.0)]
    assert d.record.moves == moves and d.pos == HOME
    assert [e.kind for e in d.record.events] == [EventKind.PICKUP, EventKind.DELIVERY]


def test_a_path_that_reaches_a_pickup_early_is_asked_again_to_leave_later():
    a = task(1, (2, 0), (4, 0), t_start=10.0)
    d = drive()
    run = Run(d, route(a))
    assert run.effect == Sleep(8.0)
    assert run.send(now=8.0) == RequestPath([(2, 0), (4, 0), HOME], 0.0, 100.0)
    early = path(line(0, 4), t0=7.0)  # (the planner had it there at 9, before t_start)
    assert run.path(early) == RequestPath([(2, 0), (4, 0), HOME], 9.0, 100.0)
    assert d.record.late_departures == 1


def test_a_pickup_reached_before_its_start_holds_the_robot_there_until_then():
    a = task(1, (2, 0), (4, 0), t_start=10.0)
    d = drive()
    run = Run(d, route(a))
    run.send(now=8.0)
    run.path(path(line(0, 4), t0=7.0))
    # the planner still has it there early: it stops on the pickup and holds until t_start
    assert run.path(path(line(0, 4), t0=7.0)).free == Stop((4, 0), 11.0)
    assert run.on() == RequestPath([(2, 0), (4, 0), HOME], 10.0, 100.0)
    assert d.pos == (2, 0) and d.record.early_stops == 1 and run.reached() == []
    # the held path starts on the pickup: it is reached when the hold there ends
    run.path(path([(2, 0), (2, 0), *line(3, 4), *line(3, 0)], t0=9.0))
    assert run.on() == TripDone(HOME)
    assert run.reached() == [(1, "pickup", 10.0, None), (1, "delivery", 12.0, 10.0)]


def test_a_long_wait_on_a_station_is_spent_at_home():
    a = task(1, (5, 0), (7, 0), t_start=50.0)
    d = drive(pos=(5, 0))  # it stands on the pickup, 45 time units early
    run = Run(d, route(a))
    assert run.effect == RequestPath([HOME], 0.0, 30.0)
    assert run.path(path(line(5, 0))) == Arrive(1.0)  # (no expectation: the route waits)
    assert run.on() == RequestPath([(5, 0), (7, 0), HOME], 0.0, 100.0)
    assert Sleep(45.0) in run.seen and d.record.waits_away == 1 and d.pos == HOME


def test_a_wait_after_a_walk_cut_short_is_planned_not_slept_where_it_stopped():
    a = task(1, (5, 0), (7, 0), t_start=50.0)
    d = drive(pos=(5, 0))
    run = Run(d, route(a))
    run.path(path(line(5, 0)))  # (on its way to wait at home)
    run.send(now=1.0)
    assert run.effect == Arrive(2.0) and d.pos == (4, 0)
    assert d.replan(1.0, None, 1.5) == [StopNow()]
    # it stands where the planner had it driving on: the planner holds it there until 49
    assert run.send(now=1.5) == RequestPath([(5, 0), (7, 0), HOME], 49.0, 100.0)


def test_a_replan_with_no_point_ahead_cuts_the_walk_where_the_robot_is():
    a = task(1, (4, 0), (6, 0))
    d = drive()
    run = Run(d, route(a))
    run.send()
    run.path(path(line(0, 6) + line(5, 0)))
    assert run.on(Arrive) == Arrive(1.0)
    run.send(now=1.0)
    assert run.on(Arrive) == Arrive(2.0)
    assert d.replan(1.0, None, 1.4) == [StopNow()] and d.stopped
    # the shell's sleep ends at once: the move under way is given up, it asks from (1, 0)
    assert run.send(now=1.4) == Sleep(0.0)
    assert run.send() == RequestPath([(4, 0), (6, 0), HOME], 0.0, 100.0)
    assert d.pos == (1, 0) and len(d.record.moves) == 1 and d.record.replans == 1
    d.asked(1.5)  # (the request went out)
    assert not d.stopped
    assert d.replan(1.45, None, 1.6) == []  # a notice sent before that request is moot


def long_walk():
    """A robot on its way to a pickup 10 cells ahead, at 1.0 on (1, 0)."""
    a = task(1, (10, 0), (12, 0))
    d = drive()
    run = Run(d, route(a))
    run.send()
    run.path(path(line(0, 12) + line(11, 0)))
    run.on(Arrive)
    run.send(now=1.0)
    assert run.on(Arrive) == Arrive(2.0) and d.pos == (1, 0)
    return d, run


def test_a_replan_stops_the_robot_at_a_point_ahead_short_of_the_robot_in_the_way():
    d, run = long_walk()
    # told at 1.0 that its path meets a robot at 6.0: it asks from the first cell it leaves
    # half a time unit ahead or later, (2, 0) at 2.0, a tick before the meeting
    ask = AskAhead(1, (2, 0), [(10, 0), (12, 0), HOME], 0.0, 100.0, 2.0, 0.5)
    assert d.replan(1.0, 6.0, 1.0) == [ask]
    assert d.replan(1.1, 7.0, 1.1) == []  # stopping ahead of it already
    assert run.send(now=2.0) == AwaitAhead(1, 2.5)  # on the switch point, for the reply
    new = path([(2, 0), (2, 0), (2, 0), *line(3, 12), *line(11, 0)], t0=2.0)
    assert run.path(new, now=2.2) == Acknowledge(2.0, new, 1.0)
    # it takes the new path up there (no request from where it stands)
    assert isinstance(run.send(), ExpectFree) and run.send() == Arrive(3.0)
    assert d.pos == (2, 0) and d.record.replans == d.record.replans_ahead == 1
    assert d.record.switches == 0


def test_a_robot_stopping_ahead_with_no_new_path_waits_there_and_asks_again():
    d, run = long_walk()
    assert isinstance(d.replan(1.0, 6.0, 1.0)[0], AskAhead)
    assert run.send(now=2.0) == AwaitAhead(1, 2.5)
    assert run.send(NoPath(), now=2.5) == CancelAhead(1)
    assert run.send() == Sleep(0.0)
    assert run.send() == RequestPath([(10, 0), (12, 0), HOME], 0.0, 100.0)
    assert d.pos == (2, 0) and d.record.replans == d.record.replans_ahead == 1


def test_a_replan_due_before_any_point_ahead_stops_the_robot_at_once():
    d, run = long_walk()
    assert d.replan(1.0, 2.5, 1.0) == [StopNow()]  # (it leaves (2, 0) at 2.0: too late)


def homing():
    """A robot that delivered at 3.0 and walks home along y = 1, at 3.0 on (3, 0)."""
    a = task(1, (2, 0), (3, 0))
    d = drive()
    run = Run(d, route(a))
    run.send()
    run.path(path([*line(0, 3), *line(3, 0, y=1), HOME]))
    run.on(Arrive)
    while run.effect != Arrive(4.0):
        run.send(now=max(run.now, getattr(run.effect, "until", 0.0)))
    assert d.homing and not d.goal and d.pos == (3, 0)
    return d, run


GROWN = task(2, (5, 5), (6, 5))


@pytest.mark.parametrize("late_by", [0.0, 0.4])
def test_a_route_grown_on_the_way_home_is_taken_up_at_a_point_ahead(late_by):
    d, run = homing()
    ask = AskAhead(1, (3, 1), [(5, 5), (6, 5), HOME], 0.0, 100.0, 4.0, 0.5)
    assert d.commit(route(GROWN), 3.0) == [ask]
    assert d.record.extensions == 1 and d.record.commits == [(3.0, [2])]
    assert run.send(now=4.0) == AwaitAhead(1, 4.5)
    new = path([(3, 1), (3, 2), (3, 3), (3, 4), (3, 5), (4, 5), (5, 5), (6, 5)], t0=4.0)
    # a reply there by half a tick after the switch time is in time (the loop woke late)
    assert run.path(new, now=4.0 + late_by) == Acknowledge(4.0, new, 1.0)
    assert isinstance(run.send(), ExpectFree) and run.send() == Arrive(5.0)
    assert d.record.switches == 1 and d.leg == new


def test_a_path_asked_ahead_too_late_is_not_waited_for_the_robot_drives_on_and_asks_again():
    d, run = homing()
    d.commit(route(GROWN), 3.0)
    assert run.send(now=4.0) == AwaitAhead(1, 4.5)
    reply = path([(3, 1), (3, 2)], t0=4.0)
    assert run.path(reply, now=4.6) == CancelAhead(1)  # (more than half a tick late)
    # on along the old path, asking from further on (the first move leaving at 5.1 or later)
    assert run.send() == AskAhead(2, (1, 1), [(5, 5), (6, 5), HOME], 0.0, 100.0, 6.0, 0.5)
    assert run.send() == Arrive(5.0)
    assert d.record.late_switches == 1 and d.record.switches == 0


def test_a_route_grown_before_the_walks_points_are_reached_is_asked_ahead_once_they_are():
    a = task(1, (2, 0), (3, 0))
    d = drive()
    run = Run(d, route(a))
    run.send()
    run.path(path([*line(0, 3), *line(3, 0, y=1), HOME]))
    run.on(Arrive)
    run.send(now=1.0)
    assert d.commit(route(GROWN), 1.0) == [] and d.grow_after_goal
    assert run.on(AskAhead).at == 4.0 and d.pos == (3, 0)
    assert run.reached()[-1] == (1, "delivery", 3.0, 2.0)


def test_a_commitment_with_no_trip_under_way_starts_one():
    assert drive().commit(route(GROWN), 0.0) == [StartTrip(route(GROWN))]


def test_a_piece_that_cannot_be_delivered_in_time_is_handed_back():
    a, b = task(1, (2, 0), (4, 0)), task(2, (6, 0), (8, 0), t_end=7.5)
    d = drive()
    run = Run(d, route(a, b))
    assert run.send() == RequestPath([(2, 0), (4, 0)], 0.0, 100.0)
    # at (4, 0) at 4.0, b's delivery is 4 cells on: 8.0, after its deadline
    assert run.path(path([*line(0, 4), (4, 1)])) == HandBack([b])
    assert run.send().free == Stop((4, 0), 4.0)
    assert [p.task.id for p in d.trip.targets] == [1, 1]
    assert ExecutedEvent(2, EventKind.HANDED_BACK, 0.0) in d.record.events


def test_no_path_before_the_deadline_abandons_the_trip():
    a = task(1, (2, 0), (4, 0))
    d = drive()
    run = Run(d, route(a))
    run.send()
    assert run.send(NoPath(), now=0.0) == TripDone(HOME)
    assert [e.kind for e in d.record.events] == [EventKind.ABANDONED, EventKind.ABANDONED]


def test_a_piece_given_up_to_another_robot_is_passed_by():
    a, b = task(1, (2, 0), (3, 0)), task(2, (5, 0), (6, 0))
    d = drive()
    steps = d.start(route(a, b), 0.0)
    d.give_up([2], 0.0)
    assert steps.send(Done(), 0.0) == Sleep(0.0)
    assert steps.send(Done(), 0.0) == RequestPath([(2, 0), (3, 0), HOME], 0.0, 100.0)
    assert ExecutedEvent(2, EventKind.YIELDED, 0.0) in d.record.events


def test_a_commitment_among_the_trips_not_begun_is_driven_in_its_new_order():
    a, b, c = task(1, (2, 0), (3, 0)), task(2, (4, 0), (5, 0)), task(3, (9, 0), (10, 0))
    d = drive()
    run = Run(d, route(a, c))
    assert run.send() == RequestPath([(2, 0), (3, 0)], 0.0, 100.0)  # a's segment
    expected = run.path(path(line(0, 3)))
    assert [(p.task.id, p.eta) for p in expected.points] == [(1, 2.0), (1, 3.0), (3, 9.0),
                                                              (3, 10.0)]
    run.send()
    # b goes in before c, which is not begun: the walk to a goes on, then b, then c
    assert d.commit(route(b), 1.0, order=route(b, c)) == []
    assert [p.task.id for p in d.trip.targets] == [1, 1, 2, 2, 3, 3]
    assert run.on() == RequestPath([(4, 0), (5, 0)], 0.0, 100.0)
    assert run.reached() == [(1, "pickup", 2.0, None), (1, "delivery", 3.0, 2.0)]
    run.path(path(line(3, 5), t0=3.0))
    assert run.on() == RequestPath([(9, 0), (10, 0), HOME], 0.0, 100.0)
    assert d.record.committed[-2:] == route(b)


def test_a_new_order_before_the_pickup_the_robot_drives_to_is_taken_up_at_a_point_ahead():
    a, b = task(1, (8, 0), (9, 0)), task(2, (4, 0), (4, 1))
    d = drive()
    run = Run(d, route(a))
    run.send()
    run.path(path(line(0, 9) + line(8, 0)))
    assert run.on(Arrive) == Arrive(1.0)
    # b goes in before a, whose pickup is still ahead: the robot asks for b's segment from
    # a point ahead of it (the planner hears first), before it reaches any of a's points
    asks = d.commit(route(b), 0.0, order=route(b, a))
    assert asks == [AskAhead(1, (1, 0), [(4, 0), (4, 1)], 0.0, 100.0, 1.0, 0.5)]
    assert [p.task.id for p in d.trip.targets] == [2, 2, 1, 1]
    assert run.send(now=1.0) == AwaitAhead(1, 1.5)
    new = path(line(1, 4) + [(4, 1)], t0=1.0)
    assert run.path(new) == Acknowledge(1.0, new, 1.0)
    run.send()
    assert run.on() == RequestPath([(8, 0), (9, 0), HOME], 0.0, 100.0)
    assert run.reached() == [(2, "pickup", 4.0, None), (2, "delivery", 5.0, 4.0)]
