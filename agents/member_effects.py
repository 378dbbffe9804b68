"""What the swarm member hands its shell (agents/member.py): a commitment to drive, pieces to
drop from the trip, whether to send the state and when to step again, and what a state
message was to it."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from .tasks import RoutePoint


@dataclass
class Commit:
    """Step output: this robot committed to these items; serve them along `route`, at the
    end of what it drives, or, with `order`, in the route ahead in that order (the items
    went in among committed trips not yet begun)."""

    items: list[int]
    route: list[RoutePoint]
    order: list[RoutePoint] | None = None


@dataclass(frozen=True)
class Step:
    """What a step asks the shell to do: drive a commitment, drop pieces from the trip."""

    commit: Commit | None = None
    give_up: list[int] = field(default_factory=list)  # pieces another robot keeps


@dataclass(frozen=True)
class Speak:
    """Whether to send the state now, and how soon to step again if nothing arrives first."""

    send: bool
    step_in: float  # time units from now


class Received(Enum):
    """What a state message was to its receiver (`SwarmMember.on_state_message`)."""

    FOREIGN = "foreign"  # not of this fleet: dropped (the shell counts it)
    REPEAT = "repeat"  # a heartbeat repeating what was merged
    MERGED = "merged"  # merged (the shell asks `wants_step()`)
