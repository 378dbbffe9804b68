"""The consensus table of one robot as arrays: per item its believed winner and winning bid.

Columns are the ids of every item the robot heard of, sorted, so that a received state (rows
of ids, winners and bids) is laid over the table by one `searchsorted`, and Table I is applied
to every row at once (`consensus.actions`). A winner of -1 is "no winner" (bid 0.0).
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

NONE = -1


class BidTable:
    """`winner[c]`, `bid[c]` of the item `ids[c]`; `live[c]`: the item is in the auction
    (known as an item, not only as a bid or a final); `final[c]`: committed or delivered."""

    def __init__(self) -> None:
        self.ids = np.zeros(0, dtype=np.int64)
        self.winner = np.zeros(0, dtype=np.int64)
        self.bid = np.zeros(0)
        self.live = np.zeros(0, dtype=bool)
        self.final = np.zeros(0, dtype=bool)
        self._col: dict[int, int] = {}
        self.layout = 0  # counts the changes of the columns
        self._dict: dict[int, tuple[int, float]] | None = None
        self._z: dict[int, int] | None = None

    def __len__(self) -> int:
        return len(self.ids)

    # --- columns ------------------------------------------------------------------------------
    def add(self, ids: Iterable[int]) -> None:
        """Give these ids columns (no winner) if they have none."""
        new = sorted({int(j) for j in ids if int(j) not in self._col})
        if not new:
            return
        ids = np.concatenate((self.ids, np.array(new, dtype=np.int64)))
        order = np.argsort(ids, kind="stable")
        n = len(new)
        self.ids = ids[order]
        self.winner = np.concatenate((self.winner, np.full(n, NONE, dtype=np.int64)))[order]
        self.bid = np.concatenate((self.bid, np.zeros(n)))[order]
        self.live = np.concatenate((self.live, np.zeros(n, dtype=bool)))[order]
        self.final = np.concatenate((self.final, np.zeros(n, dtype=bool)))[order]
        self._col = {j: c for c, j in enumerate(self.ids.tolist())}
        self.layout += 1

    def col(self, j: int) -> int | None:
        return self._col.get(j)

    def cols(self, ids: np.ndarray) -> np.ndarray:
        """The column of each id, -1 where it has none."""
        if not len(self.ids):
            return np.full(len(ids), -1, dtype=np.intp)
        at = np.searchsorted(self.ids, ids)
        at[at >= len(self.ids)] = 0
        return np.where(self.ids[at] == ids, at, -1)

    # --- rows ---------------------------------------------------------------------------------
    def get(self, j: int) -> tuple[int, float] | None:
        c = self._col.get(j)
        if c is None or self.winner[c] == NONE:
            return None
        return int(self.winner[c]), float(self.bid[c])

    def winner_of(self, j: int) -> int | None:
        c = self._col.get(j)
        if c is None:
            return None
        w = int(self.winner[c])
        return None if w == NONE else w

    def set(self, j: int, winner: int | None, bid: float) -> None:
        c = self._col.get(j)
        if c is None:
            if winner is None:
                return
            self.add((j,))
            c = self._col[j]
        self.winner[c] = NONE if winner is None else winner
        self.bid[c] = 0.0 if winner is None else bid
        self.touch()

    def set_cols(self, cols: np.ndarray, winner: np.ndarray, bid: np.ndarray) -> None:
        self.winner[cols] = winner
        self.bid[cols] = np.where(winner == NONE, 0.0, bid)
        self.touch()

    def touch(self) -> None:
        self._dict = self._z = None

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, winners, bids) of the items with a winner, by id (copies)."""
        held = self.winner != NONE
        return self.ids[held], self.winner[held], self.bid[held]

    def as_dict(self) -> dict[int, tuple[int, float]]:
        """item -> (winner, bid) of the items with a winner (cached until a change)."""
        if self._dict is None:
            ids, w, y = self.rows()
            self._dict = dict(zip(ids.tolist(), zip(w.tolist(), y.tolist())))
        return self._dict

    def winners(self) -> dict[int, int]:
        if self._z is None:
            ids, w, _ = self.rows()
            self._z = dict(zip(ids.tolist(), w.tolist()))
        return self._z
