"""What a robot did, as its drive (agents/drive.py) and its shell record it: the report's
input (swarm/report.py), and what a robot process sends back in its summary
(swarm/summary.py)."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from .tasks import RoutePoint
from .trip import Move


class EventKind(StrEnum):
    """What a robot did to a piece: picked it up, delivered it, abandoned it (no path in
    time), handed it back (it would have been late), yielded it (a peer committed it too
    and keeps it)."""

    PICKUP = "pickup"
    DELIVERY = "delivery"
    ABANDONED = "abandoned"
    HANDED_BACK = "handed back"
    YIELDED = "yielded"


@dataclass(frozen=True, slots=True)
class ExecutedEvent:
    """One thing a robot did to piece `task` at time `t` (time units)."""

    task: int
    kind: EventKind
    t: float


@dataclass
class Executed:
    """What the robot did: its moves (absolute ticks) and its pickups and deliveries."""

    moves: list[Move] = field(default_factory=list)
    tick: float = 1.0
    events: list[ExecutedEvent] = field(default_factory=list)
    committed: list[RoutePoint] = field(default_factory=list)
    plan_failures: int = 0
    plan_timeouts: int = 0  # requests that got no reply in time (each sent again at once)
    late_departures: int = 0  # paths that reached a pickup early despite the departure bound
    early_stops: int = 0  # pickups reached before their start anyway (the robot stopped there)
    replans: int = 0  # walks cut short by the planner's `replan` (a robot stopped in the way)
    replans_ahead: int = 0  # of those, at a point ahead, short of it (the rest: at once)
    extensions: int = 0  # commitments added to the route while the robot drove it
    switches: int = 0  # of those, new paths taken up at a point ahead on the walk home
    late_switches: int = 0  # paths asked ahead that came too late: it drove on along its path
    waits_away: int = 0  # waits for a departure spent at home rather than on a station
    commits: list[tuple[float, list[int]]] = field(default_factory=list)  # (t, pieces)

    def of_kind(self, kind: EventKind) -> list[ExecutedEvent]:
        """Its events of one kind, in the order they happened."""
        return [e for e in self.events if e.kind == kind]
