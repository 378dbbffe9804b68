"""Replay and skew checks of decoded messages, sans-IO: one `Freshness` per receiver.

A MAC says who may have sent a message, not when. Within a run, each sender numbers its
messages per incarnation and type (`Sender`); a receiver accepts each number once, within a
window below the highest seen (reordering up to `window` messages passes, a replay or a
duplicate does not), and, given its clock, only messages whose `sent_at` lies within
`max_skew` of it (a message recorded and replayed much later, or stamped far ahead, is
refused). What it refuses is counted by reason.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from .messages import Message

WINDOW = 4096  # sequence numbers below the highest one still accepted once


@dataclass
class Freshness:
    clock: Callable[[], float | None] | None = None  # the receiver's time, in `sent_at` units
    max_skew: float = float("inf")
    window: int = WINDOW
    dropped: Counter = field(default_factory=Counter)
    _seen: dict[tuple, tuple[int, int]] = field(default_factory=dict)  # -> (highest, bits)
    _mask: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._mask = (1 << self.window) - 1  # (every receiver checks every message)

    def accept(self, msg: Message) -> bool:
        """Whether `msg` is fresh; a message accepted once is not accepted again."""
        now = self.clock() if self.clock is not None else None
        if now is not None and abs(msg.sent_at - now) > self.max_skew:
            self.dropped["skewed"] += 1
            return False
        key = (msg.src, msg.inc, msg.type)
        seq = msg.seq
        high, bits = self._seen.get(key, (0, 0))
        if seq > high:
            shift = seq - high
            bits = ((bits << shift) | 1) & self._mask if shift < self.window else 1
            self._seen[key] = (seq, bits)
            return True
        age = high - seq
        if age >= self.window or bits >> age & 1:
            self.dropped["replayed"] += 1
            return False
        self._seen[key] = (high, bits | 1 << age)
        return True
