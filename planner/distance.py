"""Distance estimators: Euclidean, Manhattan, the shelf-aware Eq. 8, and exact grid distances.

All share one call shape, `d(a, b, size=1) -> float`, the number of moves an agent of footprint
`size` needs from cell `a` until cell `b` lies inside its footprint (exact), or an estimate of it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.warehouse import Layout

from .cells import CellTable

ESTIMATORS = ("euclid", "manhattan", "eq8", "exact")


class Estimator(Protocol):
    name: str

    def __call__(self, a: Cell, b: Cell, size: int = 1) -> float: ...


class Euclid:
    name = "euclid"

    def __call__(self, a: Cell, b: Cell, size: int = 1) -> float:
        return math.hypot(a[0] - b[0], a[1] - b[1])

    def matrix(self, a: np.ndarray, b: np.ndarray, size: int = 1) -> np.ndarray:
        return np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])


class Manhattan:
    name = "manhattan"

    def __call__(self, a: Cell, b: Cell, size: int = 1) -> float:
        return abs(a[0] - b[0]) + abs(a[1] - b[1])

    def matrix(self, a: np.ndarray, b: np.ndarray, size: int = 1) -> np.ndarray:
        return (np.abs(a[:, None, 0] - b[None, :, 0])
                + np.abs(a[:, None, 1] - b[None, :, 1])).astype(float)


class ShelfAware:
    """Eq. 8: Manhattan where a straight rectangular path exists, else the detour around the
    shelf column through the nearer cross-aisle. `transpose` serves maps whose shelves run along y."""

    name = "eq8"

    def __init__(self, layout: Layout, transpose: bool = False) -> None:
        self.layout = layout
        self.transpose = transpose

    def straight(self, a: Cell, b: Cell) -> bool:
        """One of Eq. 8's four conditions for a rectangular path holds."""
        if self.transpose:
            a, b = (a[1], a[0]), (b[1], b[0])
        lay = self.layout
        ca, cb = lay.shelf_column(a[0]), lay.shelf_column(b[0])
        if ca is None or cb is None or ca != cb:
            return True  # a or b in a cross-aisle, or different shelf columns
        aisle = lay.aisle(a[1])
        return aisle is not None and aisle == lay.aisle(b[1])

    def __call__(self, a: Cell, b: Cell, size: int = 1) -> float:
        if self.transpose:
            a, b = (a[1], a[0]), (b[1], b[0])
        dy = abs(a[1] - b[1])
        lay = self.layout
        ca, cb = lay.shelf_column(a[0]), lay.shelf_column(b[0])
        same_aisle = lay.aisle(a[1]) is not None and lay.aisle(a[1]) == lay.aisle(b[1])
        if ca is None or cb is None or ca != cb or same_aisle:
            return abs(a[0] - b[0]) + dy
        return dy + min(abs(c - a[0]) + abs(c - b[0]) for c in lay.cross_aisles_of(ca))

    def matrix(self, a: np.ndarray, b: np.ndarray, size: int = 1) -> np.ndarray:
        """Eq. 8 between every row of `a` and every row of `b` (cells as (x, y) rows), the
        same numbers as `__call__`, for the all-pairs matrices of grouping."""
        if self.transpose:
            a, b = a[:, ::-1], b[:, ::-1]
        lay = self.layout
        ax, ay, bx, by = a[:, None, 0], a[:, None, 1], b[None, :, 0], b[None, :, 1]
        ca, cb, aa, ab = (self._columns(ax), self._columns(bx), self._aisles(ay),
                          self._aisles(by))
        same_aisle = (aa >= 0) & (aa == ab)
        straight = (ca < 0) | (cb < 0) | (ca != cb) | same_aisle
        left = lay.x0 + ca * lay.w - 1
        right = lay.x0 + ca * lay.w + lay.l
        detour = np.minimum(np.abs(left - ax) + np.abs(left - bx),
                            np.abs(right - ax) + np.abs(right - bx))
        dy = np.abs(ay - by)
        return np.where(straight, np.abs(ax - bx) + dy, dy + detour).astype(float)

    def _columns(self, x: np.ndarray) -> np.ndarray:
        """`Layout.shelf_column` elementwise, -1 for None."""
        lay = self.layout
        c, off = np.divmod(x - lay.x0, lay.w)
        return np.where((x >= lay.x0) & (c < lay.columns) & (off < lay.l), c, -1)

    def _aisles(self, y: np.ndarray) -> np.ndarray:
        """`Layout.aisle` elementwise, -1 for None."""
        lay = self.layout
        r, off = np.divmod(y - lay.y0, lay.h)
        inner = np.where(off < lay.thickness, -1, r + 1)
        return np.where(y < lay.y0, 0, np.where(r >= lay.rows, lay.rows, inner))


class Exact:
    """Breadth-first distance fields on the grid, one per (target, footprint size), cached:
    `GridMap.distances_from` every anchor whose footprint covers the target. A fleet's
    estimator holds one for every station of every order, so each is kept packed
    (`_pack`: two bytes a cell where the map allows) and read from that form."""

    name = "exact"

    def __init__(self, grid: GridMap) -> None:
        self.grid = grid
        self._fields: dict[tuple[Cell, int], np.ndarray] = {}  # packed (`_pack`)
        self._anchors: dict[tuple[Cell, int], Cell] = {}  # (cell, size) -> `anchor_for`

    def anchors_covering(self, target: Cell, size: int) -> list[Cell]:
        """Anchors where a size×size footprint fits and covers `target`, nearest first."""
        fits = self.grid.fits(size)
        h, w = fits.shape
        out = []
        for dy in range(size):
            for dx in range(size):
                x, y = target[0] - dx, target[1] - dy
                if 0 <= x < w and 0 <= y < h and fits[y, x]:
                    out.append((x, y))
        return out

    def field(self, target: Cell, size: int = 1) -> np.ndarray:
        """`field[y, x]`: moves from anchor (x, y) until `target` is covered; inf if never
        (a read-only array of its own)."""
        f = _unpack(self._packed(target, size))
        f.setflags(write=False)
        return f

    def compute(self, target: Cell, size: int = 1) -> np.ndarray:
        """`field(target, size)`, from the cache if it is there, else computed and not kept
        (for a caller that keeps fields in a form of its own)."""
        f = self._fields.get((target, size))
        if f is not None:
            return _unpack(f)
        return self.grid.distances_from(self.anchors_covering(target, size), size)

    def _packed(self, target: Cell, size: int) -> np.ndarray:
        key = (target, size)
        f = self._fields.get(key)
        if f is None:
            f = self._fields[key] = _pack(
                self.grid.distances_from(self.anchors_covering(target, size), size))
        return f

    def anchor_for(self, cell: Cell, size: int) -> Cell:
        """Where an agent stands when it has just reached `cell` (the cell itself for 1×1;
        kept, at most one per cell and size)."""
        if size == 1:
            return cell
        key = (cell, size)
        got = self._anchors.get(key)
        if got is None:
            anchors = self.anchors_covering(cell, size)
            got = self._anchors[key] = anchors[0] if anchors else cell
        return got

    def __call__(self, a: Cell, b: Cell, size: int = 1) -> float:
        ax, ay = self.anchor_for(a, size)
        f = self._packed(b, size)
        v = f.item(ay, ax)
        return math.inf if v == _FAR.get(f.dtype, math.inf) else float(v)

    def matrix(self, a: np.ndarray, b: np.ndarray, size: int = 1) -> np.ndarray:
        """`__call__` between every row of `a` and every row of `b`: one field per target,
        or, for a few sources and many targets (a robot's new cell against every station),
        one search per source (`_from_sources`: the same numbers)."""
        anchors = np.array([self.anchor_for((int(x), int(y)), size) for x, y in a.tolist()],
                           dtype=np.intp).reshape(-1, 2)
        if len(a) * SOURCE_SEARCHES < len(b):
            return self._from_sources(anchors, b, size)
        flat = anchors[:, 1] * self.grid.width + anchors[:, 0]
        fields = [self._packed((int(x), int(y)), size).ravel() for x, y in b.tolist()]
        if all(f.dtype == np.uint16 for f in fields):  # gathered packed, unpacked once
            raw = np.empty((len(b), len(a)), dtype=np.uint16)
            for n, f in enumerate(fields):
                raw[n] = f[flat]
            return _unpack(raw.T)
        out = np.empty((len(a), len(b)))
        for n, f in enumerate(fields):
            out[:, n] = _unpack(f[flat])
        return out


    def _from_sources(self, anchors: np.ndarray, b: np.ndarray, size: int) -> np.ndarray:
        """`matrix` by one search from each source anchor: moves are reversible, so the
        moves from an anchor until a target is covered are the fewest from it to an anchor
        covering the target."""
        g = self.grid
        fits = g.fits(size)
        h, w = fits.shape
        cover = np.full((len(b), size * size), h * w, dtype=np.intp)  # (h * w: an inf slot)
        bx, by = b[:, 0].astype(np.intp), b[:, 1].astype(np.intp)
        for m in range(size * size):  # `anchors_covering` of every target at once
            ax, ay = bx - m % size, by - m // size
            ok = (ax >= 0) & (ay >= 0) & (ax < w) & (ay < h)
            ok[ok] = fits[ay[ok], ax[ok]]
            cover[ok, m] = ay[ok] * w + ax[ok]
        out = np.empty((len(anchors), len(b)))
        for i, (x, y) in enumerate(anchors.tolist()):
            d = np.append(g.distances_from([(x, y)], size).ravel(), math.inf)
            out[i] = d[cover].min(axis=1)
        return out


SOURCE_SEARCHES = 200  # targets per source beyond which `matrix` searches from the sources
_FAR = {np.dtype(np.uint16): np.iinfo(np.uint16).max}  # a packed field's "unreachable"


def _pack(f: np.ndarray) -> np.ndarray:
    """A distance field (whole moves, inf: unreachable) in two bytes a cell, the largest
    value standing for inf, when every distance fits below it; else as it is."""
    far = _FAR[np.dtype(np.uint16)]
    finite = np.isfinite(f)
    if finite.any() and f[finite].max() >= far:
        return f
    return np.where(finite, f, far).astype(np.uint16)


def _unpack(p: np.ndarray) -> np.ndarray:
    """`_pack`'s field back as floats, inf where unreachable."""
    far = _FAR.get(p.dtype)
    if far is None:
        return np.array(p, dtype=float)
    out = p.astype(float)
    out[p == far] = math.inf
    return out


class Memo:
    """A memoising wrapper: auctions and baselines ask for the same pairs many times, and
    one memo can be shared by every agent of a fleet."""

    def __init__(self, d: Estimator) -> None:
        self.d = d.d if isinstance(d, Memo) else d
        self.name = getattr(self.d, "name", "?")
        self.cache: dict[tuple[Cell, Cell, int], float] = {}
        self._tables: dict[int, CellTable] = {}

    def table(self, size: int) -> CellTable:
        """The dense table of this estimator's distances for footprint `size` (shared by
        everyone sharing this memo)."""
        t = self._tables.get(size)
        if t is None:
            t = self._tables[size] = CellTable(self.d, size)
        return t

    def __call__(self, a: Cell, b: Cell, size: int = 1) -> float:
        key = (a, b, size)
        v = self.cache.get(key)
        if v is None:
            v = self.cache[key] = float(self.d(a, b, size))
        return v


def path_lengths(d: Estimator, legs: Sequence[tuple[Cell, Cell, int]]) -> list[float]:
    """`d(a, b, size)` of every leg, the same numbers, with nothing kept after: for the exact
    estimator one field per distinct (target, size), computed and let go (a report's routes
    name every station of the run, and a cache of them all would outweigh the run)."""
    inner = d.d if isinstance(d, Memo) else d
    if not isinstance(inner, Exact):
        return [float(d(a, b, size)) for a, b, size in legs]
    by_target: dict[tuple[Cell, int], list[int]] = {}
    for n, (_, b, size) in enumerate(legs):
        by_target.setdefault((b, size), []).append(n)
    out = [0.0] * len(legs)
    for (b, size), ns in by_target.items():
        f = inner.compute(b, size)
        for n in ns:
            x, y = inner.anchor_for(legs[n][0], size)
            out[n] = float(f[y, x])
    return out


def distance_matrix(d: Estimator, a: list[Cell], b: list[Cell], size: int = 1) -> np.ndarray:
    """`d` between every cell of `a` and every cell of `b`, vectorised where `d` can be."""
    inner = d.d if isinstance(d, Memo) else d
    if hasattr(inner, "matrix") and a and b:
        return inner.matrix(np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64), size)
    return np.array([[d(p, q, size) for q in b] for p in a], dtype=float).reshape(len(a), len(b))


def make_estimator(name: str, grid: GridMap, layout: Layout | None = None) -> Memo:
    """A memoised estimator by name. Eq. 8 needs the shelf layout; on a map without one it is
    refused, never silently swapped."""
    if name == "euclid":
        return Memo(Euclid())
    if name == "manhattan":
        return Memo(Manhattan())
    if name == "exact":
        return Memo(Exact(grid))
    if name == "eq8":
        if layout is None:
            raise ValueError("estimator eq8: the map has no shelf layout; use exact or manhattan")
        return Memo(ShelfAware(layout))
    raise ValueError(f"estimator: unknown {name!r}; choose one of {', '.join(ESTIMATORS)}")
