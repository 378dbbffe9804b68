"""What the drive (agents/drive.py) asks its shell to do, and what the shell tells it back.

Each effect a trip's steps return is answered by one event: `PathArrived` or `NoPath` for
the two that ask for a path (`RequestPath`, `AwaitAhead`), `Done` for every other. Times are
the swarm's, in time units.
"""
from __future__ import annotations

from dataclasses import dataclass

from gcbha.scenarios.model import Task

from .score import Stop
from .tasks import RoutePoint
from .trip import Cell, Move

Planned = tuple[list[Move], float]  # a path's moves (in ticks) and its tick


# --- events ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PathArrived:
    """The planner's path: `moves` in ticks of `tick` time units."""

    moves: list[Move]
    tick: float


@dataclass(frozen=True)
class NoPath:
    """No path: refused, never answered, or too late to take up."""


@dataclass(frozen=True)
class Done:
    """The effect was carried out (a sleep ended, a report or acknowledgement went out)."""


Event = PathArrived | NoPath | Done


# --- effects of a trip's steps -----------------------------------------------------------
@dataclass(frozen=True)
class RequestPath:
    """Ask for a path from where the robot stands now through `cells`, staying put until
    `hold` first; keep asking (backing off) while none is found, until `deadline`. Every
    request sent is told to the drive (`Drive.asked`)."""

    cells: list[Cell]
    hold: float
    deadline: float


@dataclass(frozen=True)
class Sleep:
    """Sleep until `until` (nothing cuts it short)."""

    until: float


@dataclass(frozen=True)
class Arrive:
    """The move under way arrives at `until`: sleep until then, unless a replan (`StopNow`)
    cuts the sleep short, or has already."""

    until: float


@dataclass(frozen=True)
class Reached:
    """A point of the route was reached at `t`: the member is told (`SwarmMember.reached`);
    a delivery is reported, with the time of its pickup (`pickup_t`)."""

    task: int
    kind: str  # "pickup" | "delivery"
    t: float
    pickup_t: float | None = None  # deliveries only


@dataclass(frozen=True)
class HandBack:
    """These pieces cannot be delivered in time: give them back to the auction
    (`SwarmMember.hand_back`)."""

    tasks: list[Task]


@dataclass(frozen=True)
class ExpectFree:
    """When each point of the committed route is now expected to be reached
    (`SwarmMember.expect_route`): by the planner's path over the segment under way, then by
    the lower bound on travel."""

    points: tuple[RoutePoint, ...]

    @property
    def free(self) -> Stop:
        """Where and when the whole route is expected to end."""
        return Stop(self.points[-1].pos, self.points[-1].eta)


@dataclass(frozen=True)
class AskAhead:
    """Start asking, in the background, for a path from `start` at time `at` on the path the
    robot walks, through `cells`, first staying at `start` until `hold`: one try, its reply
    taken up to `slack` after `at`. `ask` numbers it for `AwaitAhead` and `CancelAhead`."""

    ask: int
    start: Cell
    cells: list[Cell]
    hold: float
    deadline: float
    at: float
    slack: float


@dataclass(frozen=True)
class CancelAhead:
    """Give up the request `ask` (its reply, if any, is not taken up)."""

    ask: int


@dataclass(frozen=True)
class AwaitAhead:
    """Wait for the reply to the request `ask`, until `until` at most."""

    ask: int
    until: float


@dataclass(frozen=True)
class Acknowledge:
    """The path asked for at `at` is taken up: tell the planner (`plan_ack`)."""

    at: float
    moves: list[Move]
    tick: float


@dataclass(frozen=True)
class TripDone:
    """The trip is over, the robot at `pos`: back to bidding (`SwarmMember.trip_done`)."""

    pos: Cell


# --- effects of what comes from outside a trip's steps -----------------------------------
@dataclass(frozen=True)
class StartTrip:
    """Drive a new trip along `route` (`Drive.start`)."""

    route: list[RoutePoint]


@dataclass(frozen=True)
class StopNow:
    """Stop at once: cut the `Arrive` under way (the path meets a robot in the way)."""


Effect = (RequestPath | Sleep | Arrive | Reached | HandBack | ExpectFree | AskAhead
          | CancelAhead | AwaitAhead | Acknowledge | TripDone | StartTrip | StopNow)
