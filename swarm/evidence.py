"""Which delivery claims the report believes: a piece counts as delivered by a robot only
when that robot's executed moves carry it, from its pickup cell (at or after the task's
start) to its delivery cell (at the claimed time). A claim (a `delivery` message, or an
event in the robot's own record) that no executed move supports is rejected with a reason.
"""
from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections import Counter
from dataclasses import dataclass, field

from gcbha.scenarios.model import Agent, Task

EPS = 1e-6


@dataclass
class Track:
    """Where a robot stood over the run: `(since, until, cell)` spans from its moves (a
    moving robot is at its destination cell from the move's arrival on), in time order, so
    that a moment's spans are found by bisection."""

    agent: Agent
    spans: list[tuple[float, float, tuple[int, int]]]
    _since: list[float] = field(init=False, repr=False)
    _until: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._since = [a for a, _, _ in self.spans]
        self._until = [b for _, b, _ in self.spans]

    @classmethod
    def of(cls, agent: Agent, start: tuple[int, int], moves: list, tick: float) -> Track:
        spans, since, here = [], 0.0, start
        for _, _, _, t_arr, x1, y1 in sorted(moves, key=lambda m: m[3]):
            t = t_arr * tick
            spans.append((since, t, here))
            since, here = t, (int(x1), int(y1))
        spans.append((since, float("inf"), here))
        return cls(agent, spans)

    def covers(self, cell: tuple[int, int], lo: float, hi: float) -> bool:
        """Whether the footprint covered `cell` at some moment in [lo, hi]."""
        first = bisect_left(self._until, lo - EPS)
        last = bisect_right(self._since, hi + EPS)
        return any(self.agent.covers(pos, cell) for _, _, pos in self.spans[first:last])

    def at(self, t: float) -> tuple[int, int]:
        return self.spans[bisect_right(self._since, t + EPS) - 1][2]


def why_not(track: Track | None, piece: Task, t: float, end: float) -> str | None:
    """None when the robot's moves carried `piece` to its delivery cell by `t`; else why
    the claim is rejected."""
    if track is None:
        return "no such robot"
    if not 0.0 <= t <= end + EPS:
        return "claimed for a time outside the run"
    if not track.agent.covers(track.at(t), piece.delivery):
        return "its moves do not reach the delivery cell at that time"
    if not track.covers(piece.pickup, piece.t_start, t):
        return "its moves never reach the pickup cell before"
    return None


def judge(claims: dict[int, set[tuple[int, float]]], tracks: dict[int, Track],
          pieces: dict[int, Task], end: float
          ) -> tuple[dict[int, list[tuple[int, float]]], Counter]:
    """The supported deliveries per piece (earliest first), and the rejected claims counted
    by reason."""
    accepted: dict[int, list[tuple[int, float]]] = {}
    rejected: Counter = Counter()
    for j, got in claims.items():
        piece = pieces.get(j)
        for rid, t in sorted(got, key=lambda e: e[1]):
            reason = "an unknown piece" if piece is None else \
                why_not(tracks.get(rid), piece, t, end)
            if reason is None:
                if all(r != rid for r, _ in accepted.get(j, [])):
                    accepted.setdefault(j, []).append((rid, t))
            else:
                rejected[f"delivery: {reason}"] += 1
    return accepted, rejected
