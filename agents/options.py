"""The named choices of the robots and the allocators, each an enum defined once. They are
`StrEnum`s: a member equals its string, so a value read from a flag, a file or a message
compares, hashes and serialises as the string it stands for."""
from __future__ import annotations

from enum import StrEnum
from typing import TypeVar

from gcbha.planner.distance import ESTIMATORS

E = TypeVar("E", bound=StrEnum)


class Algorithm(StrEnum):
    """The auction a swarm runs: gcbha groups the tasks (Alg. 3); cbga and cbba auction
    them as they are."""

    GCBHA = "gcbha"
    CBGA = "cbga"
    CBBA = "cbba"


class GroupBid(StrEnum):
    """How a group of Alg. 3 is scored: as its virtual task (the paper), along its members'
    route, or as its members carried together."""

    VIRTUAL = "virtual"
    ROUTE = "route"
    CARRY = "carry"


class Trips(StrEnum):
    """A route over several trips, bid on while driving, or the paper's one-trip bundle."""

    MULTI = "multi"
    ONE = "one"


class Relay(StrEnum):
    """Whether a view changed only by adopting a sender's is sent at once: always, never
    (the next heartbeat carries it), or once states are seen going missing."""

    AUTO = "auto"
    ON = "on"
    OFF = "off"


class Settle(StrEnum):
    """When a robot commits: once every live member shows its whole view (`view`), or the
    head of its bundle that every live member names it the winner of (`bundle`)."""

    VIEW = "view"
    BUNDLE = "bundle"


# the distance estimators, by the names the planner gives them
EstimatorName = StrEnum("EstimatorName", [(name.upper(), name) for name in ESTIMATORS])


def values(kind: type[StrEnum]) -> tuple[str, ...]:
    """The strings of an enum's members, in order (a flag's choices)."""
    return tuple(member.value for member in kind)


def coerce(kind: type[E], value: object, field: str) -> E:
    """`value` as a member of `kind`; ValueError naming `field` and the choices."""
    try:
        return kind(value)
    except ValueError:
        raise ValueError(f"{field}: {value!r} is not one of {', '.join(values(kind))}") from None


def bid_rule(group_bid: GroupBid | str | None, trips: Trips | str) -> GroupBid:
    """How a group is scored unless told (`group_bid` None): carried together on
    multi-trip routes (the bid is what the route earns), the paper's virtual task on
    one-trip bundles."""
    if group_bid is not None:
        return coerce(GroupBid, group_bid, "group_bid")
    return GroupBid.CARRY if trips == Trips.MULTI else GroupBid.VIRTUAL
