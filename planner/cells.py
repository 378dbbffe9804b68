"""A growing table of one estimator's distances between two sets of cells, for one footprint.

Bundle building asks, for every candidate item at every insertion point, how far the robot
travels from where it stands to the item's first point and from the item's last point to
the next item's first: rows are cells robots stand at (starts, the ends of items), columns
the cells they go to (the first points of items). The table computes whole blocks at once
with the estimator's `matrix` where it has one, and keeps them: a fleet sharing one `Memo`
shares its tables.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gcbha.scenarios.grid import Cell


@dataclass
class CellTable:
    """`d(source, target, size)` for every registered pair, in one dense array."""

    d: object  # an Estimator (planner.distance), called as d(a, b, size); `matrix` if it has one
    size: int
    _rows: dict[Cell, int] = field(default_factory=dict)
    _cols: dict[Cell, int] = field(default_factory=dict)
    _row_cells: list[Cell] = field(default_factory=list)
    _col_cells: list[Cell] = field(default_factory=list)
    _m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def rows(self, cells: Iterable[Cell]) -> np.ndarray:
        """The row index of each cell (registered, and its distances computed, if new)."""
        return self._index(cells, self._rows, self._row_cells, rows=True)

    def cols(self, cells: Iterable[Cell]) -> np.ndarray:
        return self._index(cells, self._cols, self._col_cells, rows=False)

    def row(self, cell: Cell) -> int:
        n = self._rows.get(cell)
        return int(self.rows([cell])[0]) if n is None else n

    @property
    def matrix(self) -> np.ndarray:
        """`matrix[r, c]`: the distance from row cell r to column cell c (read-only use)."""
        return self._m[:len(self._row_cells), :len(self._col_cells)]

    def _index(self, cells: Iterable[Cell], index: dict[Cell, int], order: list[Cell],
               rows: bool) -> np.ndarray:
        cells = list(cells)
        new = [c for c in dict.fromkeys(cells) if c not in index]
        if new:
            start = len(order)
            for n, c in enumerate(new):
                index[c] = start + n
            order.extend(new)
            self._grow()
            if rows:
                self._m[start:len(order), :len(self._col_cells)] = self._block(
                    new, self._col_cells)
            else:
                self._m[:len(self._row_cells), start:len(order)] = self._block(
                    self._row_cells, new)
        return np.fromiter((index[c] for c in cells), dtype=np.intp, count=len(cells))

    def _grow(self) -> None:
        need_r, need_c = len(self._row_cells), len(self._col_cells)
        have_r, have_c = self._m.shape
        if need_r <= have_r and need_c <= have_c:
            return
        grown = np.zeros((max(need_r, 2 * have_r, 16), max(need_c, 2 * have_c, 16)))
        grown[:have_r, :have_c] = self._m
        self._m = grown

    def _block(self, a: Sequence[Cell], b: Sequence[Cell]) -> np.ndarray:
        if not a or not b:
            return np.zeros((len(a), len(b)))
        matrix = getattr(self.d, "matrix", None)
        if matrix is not None:
            return matrix(np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64),
                          self.size)
        return np.array([[float(self.d(p, q, self.size)) for q in b] for p in a])
