"""Where a robot is along its moves at a time, and the path it has ahead: moves are
(t0, x0, y0, t1, x1, y1) in ticks of `tick` time units (a plan's, a plan_ack's)."""
from __future__ import annotations

from collections.abc import Sequence

Move = Sequence[float]
AHEAD = 60  # cells of a path ahead the page draws at most


def position(moves: Sequence[Move], tick: float, t: float,
             start: tuple[float, float]) -> tuple[float, float, bool]:
    """(x, y, moving) at time `t`: linear within a move, else where the last move before
    `t` ended (`start` before the first)."""
    k = t / tick
    x, y = start
    for t0, x0, y0, t1, x1, y1 in moves:
        if k < t0:
            break
        if k < t1:
            f = (k - t0) / (t1 - t0) if t1 > t0 else 1.0
            return x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, (x0, y0) != (x1, y1)
        x, y = x1, y1
    return float(x), float(y), False


def ahead(moves: Sequence[Move], tick: float, t: float) -> list[list[int]]:
    """The cells the moves reach after time `t`, in order (at most `AHEAD`), each once."""
    k = t / tick
    out: list[list[int]] = []
    for _t0, _x0, _y0, t1, x1, y1 in moves:
        if t1 > k and (not out or out[-1] != [int(x1), int(y1)]):
            out.append([int(x1), int(y1)])
            if len(out) >= AHEAD:
                break
    return out
