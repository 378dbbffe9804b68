"""Line of sight on a grid map: how many blocked cells the straight segment between two
cells' centres crosses (what shadows a radio: `transport.radio`, `range:R,shelves`).

The segment is walked cell by cell (a grid traversal in the manner of Amanatides and Woo):
every cell whose interior it passes through counts, a cell it only touches at a corner does
not. Counts are cached per pair of cells, since robots stand on few cells between moves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .grid import GridMap

CACHE_LIMIT = 1 << 18  # pairs remembered before the cache starts over


@dataclass
class Sight:
    grid: GridMap
    _cache: dict[tuple[int, int, int, int], int] = field(default_factory=dict, repr=False)

    def __call__(self, a: tuple[float, float], b: tuple[float, float]) -> int:
        """Blocked cells crossed from cell `a` to cell `b` (both ends included)."""
        ax, ay, bx, by = int(a[0]), int(a[1]), int(b[0]), int(b[1])
        key = (ax, ay, bx, by) if (ax, ay) <= (bx, by) else (bx, by, ax, ay)
        found = self._cache.get(key)
        if found is None:
            if len(self._cache) >= CACHE_LIMIT:
                self._cache.clear()
            found = self._cache[key] = self._walk(*key)
        return found

    def _walk(self, x: int, y: int, bx: int, by: int) -> int:
        blocked = self.grid.blocked
        dx, dy = bx - x, by - y
        sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
        # the segment's parameter t in [0, 1] at which it next crosses a vertical (x) or
        # horizontal (y) cell border, and how much t grows from one border to the next
        tx = 0.5 / abs(dx) if dx else math.inf
        ty = 0.5 / abs(dy) if dy else math.inf
        step_x = 1.0 / abs(dx) if dx else math.inf
        step_y = 1.0 / abs(dy) if dy else math.inf
        count = int(blocked[y, x])
        while (x, y) != (bx, by):
            if math.isclose(tx, ty, rel_tol=0.0, abs_tol=1e-12):  # through a corner
                x, y, tx, ty = x + sx, y + sy, tx + step_x, ty + step_y
            elif tx < ty:
                x, tx = x + sx, tx + step_x
            else:
                y, ty = y + sy, ty + step_y
            count += int(blocked[y, x])
        return count
