"""The page's colours in words: a robot's state and a piece's, with the reason a piece is
where it is (shown on hover). One rule for the live run and for a finished report."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from gcbha.scenarios.model import Task


class RobotState(str, Enum):
    BIDDING = "bidding"  # no committed route
    COMMITTED = "committed"  # driving a committed route
    CARRYING = "carrying"  # holding a piece it picked up
    WAITING = "waiting"  # executing, standing still (a hold, a wait for a path)
    DEAD = "dead"


class PieceState(str, Enum):
    PENDING = "pending"  # not released yet (online)
    RELEASED = "released"
    WON = "won"
    PICKED = "picked up"
    ON_TIME = "on time"
    LATE = "late"
    MISSED = "missed"


def robot_state(alive: bool, carrying: bool, executing: bool, moving: bool) -> RobotState:
    if not alive:
        return RobotState.DEAD
    if carrying:
        return RobotState.CARRYING
    if executing:
        return RobotState.COMMITTED if moving else RobotState.WAITING
    return RobotState.BIDDING


@dataclass(frozen=True)
class PieceFacts:
    """What is known of one piece at a time."""

    released_at: float | None  # None: not yet
    winner: int | None = None
    final: bool = False
    carrier: int | None = None
    delivered: tuple[int, float] | None = None  # (robot, time)
    missed_reason: str | None = None  # a report's reason, else derived


def piece_state(t: Task, now: float, f: PieceFacts, dead: set[int]) -> tuple[PieceState, str]:
    window = f"window [{t.t_start:g}, {t.t_end:g}]"
    if f.delivered is not None:
        r, at = f.delivered
        if at <= t.t_end + 1e-9:
            return PieceState.ON_TIME, f"delivered by robot {r} at t={at:.1f} ({window})"
        return PieceState.LATE, f"delivered by robot {r} at t={at:.1f}, after its {window}"
    if f.released_at is None:
        return PieceState.PENDING, f"not released yet ({window})"
    if t.t_end < now:
        if f.missed_reason:
            why = f.missed_reason
        elif f.winner is None:
            why = "nobody won it"
        elif f.winner in dead:
            why = f"its robot {f.winner} died"
        else:
            why = f"robot {f.winner} did not deliver it in time"
        return PieceState.MISSED, f"missed: {why} ({window})"
    if f.carrier is not None:
        return PieceState.PICKED, f"carried by robot {f.carrier} ({window})"
    if f.winner is not None:
        how = "committed" if f.final else "leads the bids, not final yet"
        return PieceState.WON, f"robot {f.winner} {how} ({window})"
    return PieceState.RELEASED, f"out since t={f.released_at:.1f}, no winner yet ({window})"
