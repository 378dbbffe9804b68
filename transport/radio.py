"""A radio that reaches only so far: who hears whom, from where the endpoints stand.

One rule for both transports (`Reach`): the memory bus asks it of one sender against every
receiver at once when a message is sent (`Reach.audience`), a Zenoh endpoint of each copy it
receives (`Reach.hears`, with the sender's position as the sample states it). The radio is
given as a flag or a fault scenario's `radio` field:

    full                 every endpoint hears every other (the default)
    range:R              endpoints within R cells of each other (Euclidean, between the
                         footprints' anchor cells)
    range:R,shelves      ... and only where the straight segment between them crosses no
                         blocked cell (steel shelving shadows a radio)
    range:R,shelves:K    ... crossing at most K blocked cells

An endpoint whose position is unknown (the planner service, the launcher) hears and is heard
by everyone. The transport knows nothing of maps: the blocked cells a segment crosses are
counted by the `SightFn` the swarm gives (scenarios/sight.py).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Position = tuple[float, float]
SightFn = Callable[[Position, Position], int]
"""`sight(a, b)`: how many blocked cells the straight segment from `a` to `b` crosses."""


class RadioError(ValueError):
    """A radio that cannot be parsed; the message is one line saying what is expected."""


SPELLING = "full, range:R, range:R,shelves or range:R,shelves:K (R > 0 cells, K >= 0)"


@dataclass(frozen=True)
class Radio:
    """How far a message reaches: everywhere (`range` None), or `range` cells, with at most
    `shelves` blocked cells on the way (None: shelves do not shadow)."""

    range: float | None = None
    shelves: int | None = None

    def __post_init__(self) -> None:
        if self.range is not None and not (math.isfinite(self.range) and self.range > 0):
            raise RadioError(f"expected a range that is a finite number > 0, got {self.range!r}")
        if self.shelves is not None and (self.range is None or self.shelves < 0):
            raise RadioError(f"expected {SPELLING}")

    @property
    def full(self) -> bool:
        return self.range is None

    @classmethod
    def parse(cls, text: str) -> Radio:
        """`full`, `range:R`, `range:R,shelves` or `range:R,shelves:K` (RadioError otherwise)."""
        if not isinstance(text, str):
            raise RadioError(f"expected {SPELLING}, got {text!r}")
        if text == "full":
            return cls()
        kind, _, rest = text.partition(":")
        parts = rest.split(",")
        if kind != "range" or not rest or len(parts) > 2:
            raise RadioError(f"expected {SPELLING}, got {text!r}")
        try:
            r = float(parts[0])
        except ValueError:
            raise RadioError(f"expected {SPELLING}, got {text!r}") from None
        shelves = None
        if len(parts) == 2:
            word, _, k = parts[1].partition(":")
            if word != "shelves" or (k and not k.isdigit()):
                raise RadioError(f"expected {SPELLING}, got {text!r}")
            shelves = int(k) if k else 0
        return cls(r, shelves)

    def __str__(self) -> str:
        if self.range is None:
            return "full"
        r = f"{self.range:g}"
        if self.shelves is None:
            return f"range:{r}"
        return f"range:{r},shelves" + (f":{self.shelves}" if self.shelves else "")


@dataclass(frozen=True)
class Reach:
    """A radio over one map: `sight` counts the blocked cells a link crosses (needed only
    when the radio's shelves shadow)."""

    radio: Radio
    sight: SightFn | None = None

    def __post_init__(self) -> None:
        if self.radio.shelves is not None and self.sight is None:
            raise ValueError("reach: a radio shadowed by shelves needs the map's sight")

    def hears(self, a: Position | None, b: Position | None) -> bool:
        """Whether endpoints standing at `a` and `b` hear each other."""
        r = self.radio
        if r.range is None or a is None or b is None:
            return True
        if (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 > r.range * r.range:
            return False
        return r.shelves is None or self.sight(a, b) <= r.shelves

    def components(self, xy: np.ndarray) -> list[list[int]]:
        """The groups of endpoints standing at `xy` (rows) that hear each other over any
        number of hops, each a sorted list of row numbers, in order of their first row."""
        group = np.full(len(xy), -1)
        out: list[list[int]] = []
        for start in range(len(xy)):
            if group[start] >= 0:
                continue
            group[start] = len(out)
            members, front = [start], [start]
            while front:
                n = front.pop()
                at = None if np.isnan(xy[n, 0]) else (float(xy[n, 0]), float(xy[n, 1]))
                for m in np.flatnonzero(self.audience(at, xy) & (group < 0)).tolist():
                    group[m] = len(out)
                    members.append(m)
                    front.append(m)
            out.append(sorted(members))
        return out

    def diameter(self, xy: np.ndarray) -> int | None:
        """The most hops between two endpoints standing at `xy` (None: they are split)."""
        near = [np.flatnonzero(self.audience(
            None if np.isnan(x) else (float(x), float(y)), xy)) for x, y in xy]
        longest = 0
        for start in range(len(xy)):
            hops = np.full(len(xy), -1)
            hops[start], front = 0, [start]
            while front:
                nxt = []
                for n in front:
                    for m in near[n].tolist():
                        if hops[m] < 0:
                            hops[m] = hops[n] + 1
                            nxt.append(m)
                front = nxt
            if (hops < 0).any():
                return None
            longest = max(longest, int(hops.max()))
        return longest

    def audience(self, a: Position | None, xy: np.ndarray) -> np.ndarray:
        """Which of the endpoints standing at `xy` (rows of x, y; NaN: unknown) hear one at
        `a`: a boolean mask, the range for all of them at once, the shelves for those in
        range."""
        r = self.radio
        if r.range is None or a is None:
            return np.ones(len(xy), dtype=bool)
        d2 = (xy[:, 0] - a[0]) ** 2 + (xy[:, 1] - a[1]) ** 2
        known = ~np.isnan(d2)
        mask = ~known | (d2 <= r.range * r.range)
        if r.shelves is not None:
            for n in np.flatnonzero(known & mask).tolist():
                if self.sight(a, (float(xy[n, 0]), float(xy[n, 1]))) > r.shelves:
                    mask[n] = False
        return mask
