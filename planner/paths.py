"""A planned path in ticks, with the occupancy indexes conflict detection needs.

A path is the list of boundary states `(t, anchor)` an agent passes: consecutive states are a
wait (same anchor, one tick later) or a move (a neighbour anchor, `period` ticks later). While
moving, the agent occupies both footprints; after its last state it stays where it is forever.
The indexes are built once per path and shared by every CBS node that holds the path.
"""
from __future__ import annotations

from .world import World


class Path:
    __slots__ = ("states", "size", "period", "start_t", "end", "cost", "final", "final_cells",
                 "occ", "keys", "edges", "redges", "arrivals", "NC", "lb", "last_at")

    def __init__(self, world: World, states: list[tuple[int, int]], size: int, period: int,
                 arrivals: tuple[int, ...] = (), lb: int | None = None) -> None:
        self.states = states
        self.size = size
        self.period = period
        self.start_t = states[0][0]
        self.end = states[-1][0]
        self.final = states[-1][1]
        i = len(states) - 1
        while i > 0 and states[i - 1][1] == self.final:
            i -= 1
        self.cost = states[i][0]  # first tick from which it stays put
        self.arrivals = arrivals
        self.lb = self.cost if lb is None else lb
        fp = world.footprints(size)
        NC = world.NC
        self.NC = NC
        self.final_cells = frozenset(fp[self.final])
        occ: list[tuple[int, ...]] = []
        keys = set()
        edges = set()
        prev_t, prev_a = states[0]
        occ.append(fp[prev_a])
        for t, a in states[1:]:
            if t - prev_t > 1:  # a slow move holds both footprints; a long wait its own
                both = tuple(set(fp[prev_a]) | set(fp[a])) if a != prev_a else fp[a]
                for _ in range(prev_t + 1, t):
                    occ.append(both)
            if a != prev_a and t - prev_t == 1 and size == 1:
                edges.add((prev_t, prev_a, a))
            occ.append(fp[a])
            prev_t, prev_a = t, a
        t0 = self.start_t
        last_at: dict[int, int] = {}
        for dt, cells in enumerate(occ):
            base = (t0 + dt) * NC
            for c in cells:
                keys.add(base + c)
                last_at[c] = t0 + dt
        self.last_at = last_at  # cell -> last tick it is occupied (before staying at the end)
        self.occ = occ  # occ[t - start_t]: occupied cells at tick t
        self.keys = frozenset(keys)
        self.edges = frozenset(edges)
        self.redges = frozenset((t, b, a) for t, a, b in edges)

    def cells_at(self, t: int) -> tuple[int, ...]:
        if t >= self.end:
            return self.occ[-1]
        return self.occ[t - self.start_t]

    def anchor_at(self, t: int) -> int:
        """The anchor at tick `t` when the agent is at a boundary; -1 while mid-move."""
        st = self.states
        if t >= self.end:
            return self.final
        lo, hi = 0, len(st) - 1
        while lo < hi:  # last state with tick <= t
            mid = (lo + hi + 1) // 2
            if st[mid][0] <= t:
                lo = mid
            else:
                hi = mid - 1
        ts, a = st[lo]
        if ts == t:
            return a
        nt, na = st[lo + 1]
        return a if na == a else -1

    def move_at(self, t: int) -> tuple[int, int, int, int] | None:
        """The move `(t_dep, u, t_arr, v)` the agent is in the middle of at tick `t`, if any."""
        st = self.states
        if t >= self.end:
            return None
        for i in range(len(st) - 1):
            t0, u = st[i]
            t1, v = st[i + 1]
            if t0 < t < t1 and u != v:
                return (t0, u, t1, v)
            if t0 >= t:
                break
        return None

    def positions(self) -> list[int]:
        """Anchor per tick from start_t to end (unit-period paths only)."""
        return [a for _, a in self.states]

    def moves(self) -> list[tuple[int, int, int, int]]:
        """`(t_dep, u, t_arr, v)` per step, consecutive waits merged into one."""
        out: list[tuple[int, int, int, int]] = []
        st = self.states
        for (t0, u), (t1, v) in zip(st, st[1:]):
            if u == v and out and out[-1][1] == u and out[-1][3] == u and out[-1][2] == t0:
                out[-1] = (out[-1][0], u, t1, u)
            else:
                out.append((t0, u, t1, v))
        return out
