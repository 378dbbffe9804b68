"""The 4-connected grid map: free and blocked cells, footprints, ASCII and MovingAI `.map` io.

Coordinates are `(x, y)` with `x` to the right and `y` down; arrays are indexed `[y, x]`.
An agent of footprint size `k` anchored at `(x, y)` covers `x..x+k-1` by `y..y+k-1`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .output import write_text
from .jsonio import InputFileError, read_text
from .limits import LIMITS

Cell = tuple[int, int]

MOVINGAI_BLOCKED = set("@OTW")
MOVINGAI_FREE = set(".GS")
DIRECTIONS: tuple[Cell, ...] = ((1, 0), (-1, 0), (0, 1), (0, -1))


class MapFormatError(ValueError):
    """A map file or grid that cannot be read; the message names the file and the fault."""


@dataclass(eq=False)
class GridMap:
    """Blocked cells as a boolean array; derived footprint masks are cached per size."""

    blocked: np.ndarray  # bool, shape (height, width)
    _fits: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _moves: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _components: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.blocked = np.asarray(self.blocked, dtype=bool)
        if self.blocked.ndim != 2 or self.blocked.size == 0:
            raise MapFormatError("grid: must be a non-empty 2-D array")

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GridMap) and np.array_equal(self.blocked, other.blocked)

    def __hash__(self) -> int:
        return hash((self.width, self.height, self.blocked.tobytes()))

    def in_bounds(self, cell: Cell) -> bool:
        x, y = cell
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, cell: Cell) -> bool:
        return self.in_bounds(cell) and not self.blocked[cell[1], cell[0]]

    def fits(self, size: int) -> np.ndarray:
        """`fits(k)[y, x]` is True when a k×k footprint anchored at (x, y) lies on free cells."""
        mask = self._fits.get(size)
        if mask is None:
            free = ~self.blocked
            h, w = free.shape
            mask = np.zeros_like(free)
            if size <= h and size <= w:
                # sum over each k×k window with an integral image
                integral = np.zeros((h + 1, w + 1), dtype=np.int32)
                integral[1:, 1:] = np.cumsum(np.cumsum(free, axis=0), axis=1)
                k = size
                window = (integral[k:, k:] - integral[:-k, k:] - integral[k:, :-k]
                          + integral[:-k, :-k])
                mask[: h - k + 1, : w - k + 1] = window == k * k
            mask.setflags(write=False)
            self._fits[size] = mask
        return mask

    def footprint_free(self, cell: Cell, size: int = 1) -> bool:
        return self.in_bounds(cell) and bool(self.fits(size)[cell[1], cell[0]])

    def neighbours(self, cell: Cell, size: int = 1) -> list[Cell]:
        """Cells one step away where a k×k footprint fits (waiting is not included)."""
        x, y = cell
        fits = self.fits(size)
        out = []
        for dx, dy in DIRECTIONS:
            nx, ny = x + dx, y + dy
            if 0 <= nx < self.width and 0 <= ny < self.height and fits[ny, nx]:
                out.append((nx, ny))
        return out

    def moves(self, size: int = 1) -> np.ndarray:
        """`moves(k)[n]`: the anchors (index `y * width + x`) one move of a k×k footprint away
        from anchor `n`, padded with `width * height` (no anchor), cached. A breadth-first
        search is then a few array operations per distance, in numpy alone: a robot process
        needs no scipy (34 MB of its memory, 0.4 s of its start)."""
        table = self._moves.get(size)
        if table is None:
            h, w = self.height, self.width
            fits = self.fits(size)
            idx = np.arange(h * w).reshape(h, w)
            table = np.full((h * w, len(DIRECTIONS)), h * w, dtype=np.intp)
            for k, (dx, dy) in enumerate(DIRECTIONS):
                src = idx[max(0, -dy):h - max(0, dy), max(0, -dx):w - max(0, dx)]
                dst = idx[max(0, dy):h - max(0, -dy), max(0, dx):w - max(0, -dx)]
                ok = fits.ravel()[src] & fits.ravel()[dst]
                table[src[ok], k] = dst[ok]
            table.setflags(write=False)
            self._moves[size] = table
        return table

    def distances_from(self, sources: list[Cell], size: int = 1) -> np.ndarray:
        """Breadth-first moves of a k×k anchor from the nearest source anchor to every anchor
        (`inf` where unreachable or where the footprint does not fit); sources that do not fit
        are ignored. Used to place work where every footprint size can reach it."""
        h, w = self.height, self.width
        starts = sorted({y * w + x for x, y in sources if self.footprint_free((x, y), size)})
        dist = np.full(h * w + 1, np.inf)
        if starts:
            self._search(np.array(starts, dtype=np.intp), self.moves(size), dist)
        return dist[:-1].reshape(h, w)

    @staticmethod
    def _search(front: np.ndarray, moves: np.ndarray, dist: np.ndarray,
                mark: float | None = None, last: np.ndarray | None = None) -> None:
        """Breadth-first from `front` over `moves`, writing into `dist` (one slot past the
        anchors for the padding) the distance, or `mark` when given, of every anchor reached
        that `dist` still holds as `inf`; `last` is scratch of the same length."""
        dist[-1] = -1.0  # the padding is never reached
        if last is None:
            last = np.empty(len(dist), dtype=np.intp)
        dist[front] = 0.0 if mark is None else mark
        d = 0.0
        while front.size:
            d += 1.0
            step = moves[front].ravel()
            step = step[dist[step] == np.inf]
            dist[step] = d if mark is None else mark
            # each anchor once in the next front (the last of its copies), without a sort
            order = np.arange(step.size)
            last[step] = order
            front = step[last[step] == order]
        dist[-1] = np.inf

    def components(self, size: int = 1) -> np.ndarray:
        """The connected component of every anchor of a k×k footprint, `[y, x]` (-1 where it
        does not fit): two anchors share a label when the footprint can move between them."""
        labels = self._components.get(size)
        if labels is None:
            h, w = self.height, self.width
            fits, moves = self.fits(size).ravel(), self.moves(size)
            found = np.full(h * w + 1, np.inf)
            found[:-1][~fits] = -1.0
            label, last = 0.0, np.empty(len(found), dtype=np.intp)
            for n in np.flatnonzero(fits):
                if found[n] == np.inf:
                    self._search(np.array([n], dtype=np.intp), moves, found, label, last)
                    label += 1.0
            labels = found[:-1].astype(np.intp).reshape(h, w)
            labels.setflags(write=False)
            self._components[size] = labels
        return labels

    def free_cells(self, size: int = 1) -> list[Cell]:
        ys, xs = np.nonzero(self.fits(size))
        return [(int(x), int(y)) for x, y in zip(xs, ys)]

    # --- text forms -------------------------------------------------------------------------
    def to_rows(self) -> list[str]:
        """Rows of `.` (free) and `@` (blocked), the grid form of `gcbha.instance/1`."""
        return ["".join("@" if b else "." for b in row) for row in self.blocked]

    @classmethod
    def from_rows(cls, rows: list[str], source: str = "grid") -> "GridMap":
        if not rows:
            raise MapFormatError(f"{source}: no rows")
        width = len(rows[0])
        blocked = np.zeros((len(rows), width), dtype=bool)
        for y, row in enumerate(rows):
            if len(row) != width:
                raise MapFormatError(f"{source}: row {y} has {len(row)} cells, expected {width}")
            for x, ch in enumerate(row):
                if ch in MOVINGAI_BLOCKED:
                    blocked[y, x] = True
                elif ch not in MOVINGAI_FREE:
                    raise MapFormatError(f"{source}: row {y} column {x}: unknown cell {ch!r}")
        return cls(blocked)

    def ascii(self, marks: dict[Cell, str] | None = None) -> str:
        """The map as text; `marks` overlays single characters at given cells."""
        rows = [list(r) for r in self.to_rows()]
        for (x, y), ch in (marks or {}).items():
            rows[y][x] = ch[0]
        return "\n".join("".join(r) for r in rows)

    # --- MovingAI ---------------------------------------------------------------------------
    @classmethod
    def read_movingai(cls, path: str | Path) -> "GridMap":
        path = Path(path)
        try:
            lines = read_text(path).splitlines()
        except InputFileError as exc:
            raise MapFormatError(f"{path}: {exc.reason}") from None
        header: dict[str, str] = {}
        i = 0
        while i < len(lines) and lines[i].strip().lower() != "map":
            parts = lines[i].split()
            if len(parts) == 2:
                header[parts[0].lower()] = parts[1]
            elif lines[i].strip():
                raise MapFormatError(f"{path}: line {i + 1}: expected 'key value' or 'map'")
            i += 1
        if i == len(lines):
            raise MapFormatError(f"{path}: no 'map' line")
        try:
            height, width = int(header["height"]), int(header["width"])
        except (KeyError, ValueError):
            raise MapFormatError(f"{path}: header needs integer 'height' and 'width'") from None
        if not (1 <= height <= LIMITS.max_side and 1 <= width <= LIMITS.max_side
                and width * height <= LIMITS.max_cells):
            raise MapFormatError(f"{path}: header: {width}x{height} is outside 1..{LIMITS.max_side}"
                                 f" a side and {LIMITS.max_cells} cells")
        rows = [ln.rstrip("\r\n") for ln in lines[i + 1: i + 1 + height]]
        if len(rows) != height:
            raise MapFormatError(f"{path}: {len(rows)} map rows, header says {height}")
        grid = cls.from_rows(rows, source=str(path))
        if grid.width != width:
            raise MapFormatError(f"{path}: rows have {grid.width} cells, header says {width}")
        return grid

    def write_movingai(self, path: str | Path) -> None:
        text = (f"type octile\nheight {self.height}\nwidth {self.width}\nmap\n"
                + "\n".join(self.to_rows()) + "\n")
        write_text(Path(path), text)
