"""The discretised world the searches run on: flat cell indices, footprints, moves, heuristics.

Cells and anchors are flat ints `y * width + x` so that the inner loops index plain Python lists
instead of tuples and numpy scalars. Everything here is derived from the grid once and cached
per footprint size, because CBS calls the low level thousands of times on the same map; distance
fields (one per target) are kept as int32 arrays, the most recently used ones up to a bound.
"""
from __future__ import annotations

from array import array
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from math import gcd

import numpy as np

from gcbha.scenarios.grid import Cell, GridMap

from .distance import Exact

INF = 10 ** 9  # "unreachable" in integer distance lists
FIELD_BYTES = 96 << 20  # what a world's kept distance fields of one kind may take at most
FIELD_MIN = 64  # fields of one kind kept however big the map


def _ints(dist: np.ndarray) -> array:
    """A float distance field (inf: unreachable) as a flat int32 array, INF for inf."""
    flat = np.where(np.isinf(dist), INF, dist).astype(np.int32).ravel()
    return array("i", flat.tobytes())


@dataclass(frozen=True)
class AgentSpec:
    """One agent as the search sees it: flat start anchor, footprint size, ticks per cell, and
    its ordered targets (flat cells; reached when the cell lies inside the footprint)."""

    id: int
    start: int
    size: int
    period: int
    goals: tuple[int, ...]
    start_t: int = 0

    @property
    def unit(self) -> bool:
        """A 1×1 agent making one-tick moves: the classic MAPF agent (swaps, rectangles)."""
        return self.size == 1 and self.period == 1


def ticks_per_unit(speeds: list[int]) -> int:
    """Ticks per time unit: the least common multiple of the speeds (= the max speed whenever
    every speed divides it, e.g. 1 and 2), so every agent needs a whole number of ticks per cell."""
    tpu = 1
    for v in speeds:
        if v < 1:
            raise ValueError(f"speed must be a positive integer, got {v}")
        tpu = tpu * v // gcd(tpu, v)
    return tpu


class World:
    """Grid-derived tables shared by every search on one map."""

    def __init__(self, grid: GridMap, exact: Exact | None = None) -> None:
        self.grid = grid
        self.W = grid.width
        self.H = grid.height
        self.NC = self.W * self.H
        self.exact = exact or Exact(grid)
        self._fits: dict[int, list[bool]] = {}
        self._nbrs: dict[int, list[tuple[int, ...]]] = {}
        self._moves: dict[int, list[tuple[int, ...]]] = {}
        self._fp: dict[int, list[tuple[int, ...]]] = {}
        self._hfield: OrderedDict[tuple[int, int], Sequence[int]] = OrderedDict()
        self._afield: OrderedDict[tuple[int, int], Sequence[int]] = OrderedDict()

    # --- coordinates --------------------------------------------------------------------------
    def flat(self, cell: Cell) -> int:
        return cell[1] * self.W + cell[0]

    def xy(self, i: int) -> Cell:
        return (i % self.W, i // self.W)

    # --- footprints ---------------------------------------------------------------------------
    def fits(self, size: int) -> list[bool]:
        f = self._fits.get(size)
        if f is None:
            f = self.grid.fits(size).ravel().tolist()
            self._fits[size] = f
        return f

    def footprints(self, size: int) -> list[tuple[int, ...]]:
        """`footprints(k)[a]`: the flat cells a k×k footprint anchored at `a` covers."""
        fp = self._fp.get(size)
        if fp is None:
            W, H = self.W, self.H
            offs = [dy * W + dx for dy in range(size) for dx in range(size)]
            fp = []
            for a in range(self.NC):
                x, y = a % W, a // W
                if x + size <= W and y + size <= H:
                    fp.append(tuple(a + o for o in offs))
                else:
                    fp.append(())
            self._fp[size] = fp
        return fp

    def anchors_over(self, cells, size: int) -> set[int]:
        """Anchors of a k×k footprint (where it fits) that would cover any of `cells`."""
        fits = self.fits(size)
        W, H = self.W, self.H
        out = set()
        for c in cells:
            x, y = c % W, c // W
            for dy in range(size):
                for dx in range(size):
                    ax, ay = x - dx, y - dy
                    if ax >= 0 and ay >= 0:
                        a = ay * W + ax
                        if fits[a]:
                            out.add(a)
        return out

    def neighbours(self, size: int) -> list[tuple[int, ...]]:
        """`neighbours(k)[a]`: anchors one step from `a` where the footprint fits."""
        nb = self._nbrs.get(size)
        if nb is None:
            fits = self.fits(size)
            W, NC = self.W, self.NC
            nb = []
            for a in range(NC):
                if not fits[a]:
                    nb.append(())
                    continue
                x = a % W
                out = []
                if x + 1 < W and fits[a + 1]:
                    out.append(a + 1)
                if x > 0 and fits[a - 1]:
                    out.append(a - 1)
                if a + W < NC and fits[a + W]:
                    out.append(a + W)
                if a - W >= 0 and fits[a - W]:
                    out.append(a - W)
                nb.append(tuple(out))
            self._nbrs[size] = nb
        return nb

    def moves(self, size: int) -> list[tuple[int, ...]]:
        """`moves(k)[a]`: the neighbours of `a` and `a` itself (a wait), built once."""
        mv = self._moves.get(size)
        if mv is None:
            mv = self._moves[size] = [nb + (a,) for a, nb in enumerate(self.neighbours(size))]
        return mv

    # --- distances ----------------------------------------------------------------------------
    def hfield(self, target: int, size: int) -> Sequence[int]:
        """Moves from each anchor until `target` lies inside the footprint (exact; INF where
        never), as a flat int array indexed like a list. The most recently used fields are
        kept (`FIELD_BYTES` in all): a lifelong planner meets a new target every leg, and a
        field of a big map is one breadth-first search away."""
        key = (target, size)
        f = self._hfield.get(key)
        if f is None:
            f = self._hfield[key] = _ints(self.exact.compute(self.xy(target), size))
            self._trim(self._hfield)
        else:
            self._hfield.move_to_end(key)
        return f

    def afield(self, anchor: int, size: int) -> Sequence[int]:
        """Moves from each anchor to exactly `anchor` (for positive constraints), kept as
        `hfield`'s are."""
        if size == 1:
            return self.hfield(anchor, 1)
        key = (anchor, size)
        f = self._afield.get(key)
        if f is None:
            f = self._afield[key] = _ints(self.grid.distances_from([self.xy(anchor)], size))
            self._trim(self._afield)
        else:
            self._afield.move_to_end(key)
        return f

    def within(self, anchor: int, size: int, radius: int) -> dict[int, int]:
        """The anchors fewer than `radius` moves of a k×k footprint from `anchor`, with their
        moves (`afield`'s numbers there), by a breadth-first search of that ball alone."""
        nbrs = self.neighbours(size)
        out = {anchor: 0}
        front = [anchor]
        for d in range(1, radius):
            nxt = []
            for a in front:
                for b in nbrs[a]:
                    if b not in out:
                        out[b] = d
                        nxt.append(b)
            if not nxt:
                break
            front = nxt
        return out

    def _trim(self, cache: OrderedDict) -> None:
        """Drop the least recently used fields beyond the cache's share of `FIELD_BYTES`."""
        keep = max(FIELD_MIN, FIELD_BYTES // (4 * self.NC))
        while len(cache) > keep:
            cache.popitem(last=False)

    def reached(self, anchor: int, target: int, size: int) -> bool:
        if size == 1:
            return anchor == target
        W = self.W
        ax, ay, tx, ty = anchor % W, anchor // W, target % W, target // W
        return ax <= tx < ax + size and ay <= ty < ay + size
