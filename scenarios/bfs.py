"""Breadth-first search over a grid's move table, compiled (numba): one pass of a queue over
the anchors, instead of a few array operations per distance level (a warehouse map's fields
run to hundreds of levels). `GridMap.distances_from` and `GridMap.components` call it; the
machine code is kept beside the sources (`cache=True`), compiled once per install."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def bfs(starts: np.ndarray, moves: np.ndarray, dist: np.ndarray, mark: float) -> None:
    """Write into `dist` (one slot per anchor and one past them, which the padding of
    `moves` names) the moves from the nearest of `starts` to every anchor reached that
    `dist` holds as `inf`, or `mark` when it is not NaN; starts are written whatever `dist`
    held. The padding slot is never reached."""
    n = dist.shape[0] - 1
    queue = np.empty(n + starts.shape[0], dtype=np.intp)
    labels = not np.isnan(mark)
    first = mark if labels else 0.0
    head = 0
    tail = 0
    for s in starts:
        dist[s] = first
        queue[tail] = s
        tail += 1
    k = moves.shape[1]
    while head < tail:
        a = queue[head]
        head += 1
        d = mark if labels else dist[a] + 1.0
        for j in range(k):
            b = moves[a, j]
            if b < n and dist[b] == np.inf:
                dist[b] = d
                queue[tail] = b
                tail += 1
