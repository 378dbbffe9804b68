"""What robots tell each other, as the auction core reads it: a consensus state (winners, bids,
stamps, finals), states stacked once for every receiver of a round (`Stack`, `Heard`), and
what a merge did to the receiver's view (`Change`)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntFlag
from functools import cached_property

import numpy as np

from .table import NONE


class Change(IntFlag):
    """What a message did to the receiver's view (truthy when anything changed)."""

    NONE = 0
    OWN = 1  # a change its neighbours cannot know of (a release of its own bids): it must speak
    # it took the sender's view of some tasks, or reset a task on the sender's word: news only
    # where the sender is not heard (every neighbour of the sender heard it too)
    ADOPTED = 2


CHANGES = tuple(Change(f) for f in range(4))  # by value: a kernel's flags as Change


@dataclass(frozen=True)
class ConsensusState:
    """What an agent tells its neighbours: per item it knows (`ids`, sorted) the winner (-1:
    none) and its bid, the timestamps `s` (one float per fleet member in fleet order; -inf: never
    heard of), and the items that are final (committed by their winner, or delivered)."""

    sender: int
    ids: np.ndarray
    winner: np.ndarray
    bid: np.ndarray
    stamps: np.ndarray
    final: dict[int, int] = field(default_factory=dict)  # item -> agent

    @classmethod
    def of(cls, sender: int, winners: dict[int, tuple[int, float]], stamps: np.ndarray,
           final: dict[int, int] | None = None) -> ConsensusState:
        """From a map item -> (winner, bid) (the items it names, all with a winner)."""
        rows = sorted(winners.items())
        return cls(sender, np.array([j for j, _ in rows], dtype=np.int64),
                   np.array([w for _, (w, _) in rows], dtype=np.int64),
                   np.array([y for _, (_, y) in rows], dtype=float), stamps, dict(final or {}))

    @cached_property
    def winners(self) -> dict[int, tuple[int, float]]:
        """item -> (winner, bid) of the items with a winner, for the readers that want a map."""
        held = self.winner != NONE
        return dict(zip(self.ids[held].tolist(), zip(self.winner[held].tolist(),
                                                     self.bid[held].tolist())))

    @cached_property
    def named(self) -> dict[int, int]:
        """item -> winner, of the items with a winner."""
        held = self.winner != NONE
        return dict(zip(self.ids[held].tolist(), self.winner[held].tolist()))

    @cached_property
    def key(self) -> bytes:
        """The rows as bytes (made once, for every receiver that compares it)."""
        return self.ids.tobytes() + self.winner.tobytes() + self.bid.tobytes()

    def same_bids(self, other: ConsensusState | None) -> bool:
        """The same winners and bids as `other` (a heartbeat repeating a state)."""
        return other is not None and (self is other or self.key == other.key)


class Stack:
    """States sent together (one round of the synchronous runner, of any core), their rows
    stacked once for every receiver. `plain`: they name the same columns (one ids array)
    and bring no finals, so that a receiver with those columns merges them by one kernel
    call."""

    def __init__(self, states: Sequence) -> None:
        self.states = list(states)
        first = self.states[0] if self.states else None
        self.plain = isinstance(first, ConsensusState) and all(
            isinstance(m, ConsensusState) and m.ids is first.ids and not m.final
            and m.stamps.shape == first.stamps.shape for m in self.states)
        if self.plain:
            self.ids = first.ids
            self.senders = np.array([m.sender for m in self.states], dtype=np.int64)
            self.winner = np.stack([m.winner for m in self.states])
            self.bid = np.stack([m.bid for m in self.states])
            self.stamps = np.stack([m.stamps for m in self.states])

    def heard(self, rows: Sequence[int]) -> Heard:
        return Heard(self, np.asarray(rows, dtype=np.intp))


@dataclass(frozen=True)
class Heard(Sequence):
    """The states of a `Stack` one receiver hears, in this order."""

    stack: Stack
    rows: np.ndarray

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, n):
        return self.stack.states[self.rows[n]]
