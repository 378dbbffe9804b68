"""Constraints on one agent's path and the table the low level checks them against.

High-level constraints (immutable, hashable):

- `Area(agent, cells, t0, t1)`: the agent occupies none of `cells` at any tick in `[t0, t1]`
  (a vertex constraint is an area of one cell over one tick; conflict forecasting and barrier
  constraints are areas over intervals). Mid-move ticks count: a slow agent occupies both
  footprints then.
- `Edge(agent, u, v, t)`: the agent does not start the move anchor `u` -> `v` at tick `t`.
- `Area(..., t1=FOREVER)`: never again from `t0` on (target reasoning: another agent's goal
  after that agent has settled there).
- `MinEnd(agent, t)`: the agent's cost exceeds `t`: it does not settle on its final anchor at
  or before tick `t` (the other branch of a target conflict).
- `At(agent, anchor, t)`: positive: at tick `t` the agent is at rest (or at a move boundary) at
  `anchor`. `NotAt` is its negation, the other branch of a disjoint split.

`Reservations` are other agents' committed paths (lifelong legs, incremental requests): space-time
cells that are taken, plus cells taken forever from some tick on (agents parked at their ends).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .world import INF, World


@dataclass(frozen=True)
class Area:
    agent: int
    cells: tuple[int, ...]
    t0: int
    t1: int


@dataclass(frozen=True)
class Edge:
    agent: int
    u: int
    v: int
    t: int


@dataclass(frozen=True)
class MinEnd:
    agent: int
    t: int


@dataclass(frozen=True)
class At:
    agent: int
    anchor: int
    t: int


@dataclass(frozen=True)
class NotAt:
    agent: int
    anchor: int
    t: int


Constraint = Area | Edge | At | NotAt | MinEnd
FOREVER = INF  # Area.t1 for a constraint without end


@dataclass
class Reservations:
    """Space-time cells other agents hold: `cells` has `t * NC + cell`; `parked[cell]` is the tick
    from which a cell is held forever; `swaps` the one-tick unit moves `(t, u, v)` others make
    (a unit agent must not make `(t, v, u)`); `last[cell]` the last tick a cell is held."""

    NC: int
    cells: set[int] = field(default_factory=set)
    parked: dict[int, int] = field(default_factory=dict)
    swaps: set[tuple[int, int, int]] = field(default_factory=set)
    last: dict[int, int] = field(default_factory=dict)
    horizon: int = 0
    owner_parked: dict[int, list[int]] = field(default_factory=dict)
    parked_by: dict[int, int] = field(default_factory=dict)  # cell -> owner parked on it
    under: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # holds beneath

    def add_path(self, owner: int, path, park: bool = True) -> None:
        """Hold a `Path`'s cells (see paths.py), and its end cells forever when `park`."""
        self.cells |= path.keys
        self.swaps |= path.edges
        last = self.last
        t = path.start_t
        for cells in path.occ:
            for c in cells:
                if last.get(c, -1) < t:
                    last[c] = t
            t += 1
        self.horizon = max(self.horizon, path.end + 1)
        if park:
            self.park(owner, path.final_cells, path.end)

    def park(self, owner: int, cells, t: int) -> None:
        """Hold `cells` for `owner` from tick `t` on. A cell another owner holds keeps that
        hold underneath, and gets it back when this one is lifted."""
        parked, by, under = self.parked, self.parked_by, self.under
        for c in cells:
            o = by.get(c)
            if o is not None and o != owner:
                under.setdefault(c, []).append((o, parked[c]))
            parked[c] = t
            by[c] = owner
        self.owner_parked[owner] = list(cells)
        self.horizon = max(self.horizon, t + 1)

    def unpark(self, owner: int) -> None:
        """Free the cells `owner` is parked on, back to the hold underneath if any (an agent
        leaving its start does not free the agent that arrived there after)."""
        parked, by, under, holds = self.parked, self.parked_by, self.under, self.owner_parked
        for c in holds.pop(owner, []):
            if by.get(c) != owner:
                continue  # another owner's hold is on top; ours underneath is stale now
            del parked[c], by[c]
            stack = under.get(c)
            while stack:
                o, t = stack.pop()
                if c in holds.get(o, ()):
                    parked[c], by[c] = t, o
                    break
            if not stack:
                under.pop(c, None)

    def free(self, cell: int, t: int) -> bool:
        return t * self.NC + cell not in self.cells and self.parked.get(cell, INF) > t


class ConstraintTable:
    """One agent's constraints, translated to its anchors for O(1) checks in the search."""

    __slots__ = ("world", "size", "forbid", "forbid_rest", "edges", "landmarks", "last",
                 "horizon", "res", "fp", "closed", "min_end")

    def __init__(self, world: World, size: int, constraints=(),
                 reserved: Reservations | None = None) -> None:
        self.world = world
        self.size = size
        self.fp = world.footprints(size)
        self.forbid: dict[int, set[int]] = {}
        self.forbid_rest: dict[int, set[int]] = {}
        self.edges: set[tuple[int, int, int]] = set()
        self.landmarks: dict[int, int] = {}
        self.last: dict[int, int] = {}  # anchor -> last tick it is forbidden
        self.res = reserved
        self.closed: dict[int, int] = {}  # anchor -> tick from which it is forbidden forever
        self.min_end = 0  # the agent may settle on its final anchor only from this tick on
        horizon = reserved.horizon if reserved is not None else 0
        for c in constraints:
            if isinstance(c, Area) and c.t1 >= FOREVER:
                anchors = world.anchors_over(c.cells, size) if size > 1 else set(c.cells)
                for a in anchors:
                    if self.closed.get(a, INF) > c.t0:
                        self.closed[a] = c.t0
                    self.last[a] = INF
                horizon = max(horizon, c.t0 + 1)
            elif isinstance(c, MinEnd):
                self.min_end = max(self.min_end, c.t + 1)
                horizon = max(horizon, c.t + 2)
            elif isinstance(c, Area):
                anchors = world.anchors_over(c.cells, size) if size > 1 else set(c.cells)
                for t in range(c.t0, c.t1 + 1):
                    self.forbid.setdefault(t, set()).update(anchors)
                for a in anchors:
                    if self.last.get(a, -1) < c.t1:
                        self.last[a] = c.t1
                horizon = max(horizon, c.t1 + 1)
            elif isinstance(c, Edge):
                self.edges.add((c.t, c.u, c.v))
                horizon = max(horizon, c.t + 1)
            elif isinstance(c, NotAt):
                self.forbid_rest.setdefault(c.t, set()).add(c.anchor)
                if self.last.get(c.anchor, -1) < c.t:
                    self.last[c.anchor] = c.t
                horizon = max(horizon, c.t + 1)
            elif isinstance(c, At):
                prev = self.landmarks.get(c.t)
                if prev is not None and prev != c.anchor:
                    self.landmarks[c.t] = -1  # contradictory: nothing satisfies it
                else:
                    self.landmarks[c.t] = c.anchor
                horizon = max(horizon, c.t + 1)
        self.horizon = horizon

    def occupied_ok(self, a: int, t: int) -> bool:
        """May the footprint at anchor `a` be occupied at tick `t` (at rest or mid-move)?"""
        f = self.forbid.get(t)
        if f is not None and a in f:
            return False
        if self.closed and self.closed.get(a, INF) <= t:
            return False
        res = self.res
        if res is not None:
            NC = res.NC
            base = t * NC
            cells = res.cells
            parked = res.parked
            for c in self.fp[a]:
                if base + c in cells or parked.get(c, INF) <= t:
                    return False
        return True

    def rest_ok(self, a: int, t: int) -> bool:
        """May the agent be at a boundary state at anchor `a` at tick `t`?"""
        lm = self.landmarks.get(t)
        if lm is not None and lm != a:
            return False
        f = self.forbid_rest.get(t)
        if f is not None and a in f:
            return False
        return self.occupied_ok(a, t)

    def holdable(self, a: int, t: int) -> bool:
        """Can the agent stay at `a` from tick `t` on forever?"""
        if t < self.min_end or self.last.get(a, -1) >= t:
            return False
        for tl, al in self.landmarks.items():
            if tl > t and al != a:
                return False
        res = self.res
        if res is not None:
            for c in self.fp[a]:
                if res.last.get(c, -1) >= t or c in res.parked:
                    return False
        return True


def copy_reservations(res: Reservations | None, NC: int) -> Reservations:
    """An independent copy (or an empty table), so a solver can extend it without side effects."""
    if res is None:
        return Reservations(NC)
    return Reservations(res.NC, set(res.cells), dict(res.parked), set(res.swaps), dict(res.last),
                        res.horizon, {k: list(v) for k, v in res.owner_parked.items()},
                        dict(res.parked_by), {c: list(v) for c, v in res.under.items()})
