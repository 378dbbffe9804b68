"""Where a robot is along its moves at a time, and where the path ahead of it starts: moves are
(t0, x0, y0, t1, x1, y1) in ticks of `tick` time units (a plan's, a plan_ack's), in order.
A `Track` finds the move under way by bisection, so a frame costs O(log moves) per robot."""
from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence

Move = Sequence[float]


class Track:
    """One robot's moves, from `start`."""

    def __init__(self, moves: Sequence[Move], tick: float, start: tuple[int, int]) -> None:
        self.moves = moves
        self.tick, self.start = tick, start
        self._ends = [m[3] for m in self.moves]
        # the cells the moves reach, each once in a row, and the first move reaching each
        self._cells: list[list[int]] = []
        self._first: list[int] = []  # per move: the index of its cell in `_cells`
        for m in self.moves:
            cell = [int(m[4]), int(m[5])]
            if not self._cells or self._cells[-1] != cell:
                self._cells.append(cell)
            self._first.append(len(self._cells) - 1)

    def _index(self, t: float) -> int:
        """The first move that ends after time `t`."""
        return bisect_right(self._ends, t / self.tick)

    def position(self, t: float) -> tuple[float, float, bool]:
        """(x, y, moving) at time `t`: linear within a move, else where the last move before
        `t` ended (`start` before the first)."""
        k, n = t / self.tick, self._index(t)
        if n < len(self.moves):
            t0, x0, y0, t1, x1, y1 = self.moves[n]
            if k >= t0:
                f = (k - t0) / (t1 - t0) if t1 > t0 else 1.0
                return x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, (x0, y0) != (x1, y1)
        if n == 0:
            return float(self.start[0]), float(self.start[1]), False
        _, _, _, _, x1, y1 = self.moves[n - 1]
        return float(x1), float(y1), False

    @property
    def cells(self) -> list[list[int]]:
        """The cells the moves reach, in order, each once in a row (the page's path)."""
        return self._cells

    def index(self, t: float) -> int:
        """Where in `cells` the path ahead of time `t` starts (len(cells): nothing ahead)."""
        n = self._index(t)
        return self._first[n] if n < len(self.moves) else len(self._cells)

    def span(self) -> tuple[float, float] | None:
        """When the first move starts and the last ends (time units; None: no moves)."""
        if not self.moves:
            return None
        return self.moves[0][0] * self.tick, self.moves[-1][3] * self.tick
