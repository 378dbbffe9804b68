"""The one leg planner: each robot's next leg against every robot's reservations (sans-IO).

Every leg a robot is given stays reserved, and its last cell is held for good from its arrival
until the robot plans again (the delay τ of lifelong DSFC-HCBS). So a leg planned later avoids
everything planned before it, and a robot may always wait where it stands. Three callers share
this object: `lifelong()` (the lifelong mode of `api.plan`, which Exp. 2 uses), the planner
service (`service.py`, a thin asyncio shell answering robots' requests) and the tests.

What it adds to a single-agent search:

- `stand(robot, anchor, tick)`: the robot is at `anchor` from `tick` on, whatever its plan
  said. The rest of its reserved path is released and where it really stands is held, from the
  last tick its plan had it there. A robot that stopped early, or never got the reply to a
  request, is then reserved where it is and not where it would have been.
- `plan(..., hold=)`: a leg that first stays put until a tick (a pickup is not served before
  its release time, so the robot waits on it).
- fast failure when a target lies under a robot parked for good (no search can succeed before
  that robot moves on); a quick search first, and a long one only when the way is not walled
  in by parked robots.
- `step_aside`: a waiting robot moves to a nearby cell that holds no target (deadlocks).
- the keep-clear zone (`keep_clear`, e.g. every cell a footprint covers on a station): a
  request whose last target lies in it gets a path that goes on to a siding just outside it.
  A robot waits between legs where its last leg ended, and one waiting on a station holds it
  from everyone bound there: robots sharing a station would wait for each other, or each
  stand on the other's next target for good.
- `halt(robot, tick)`: the robot went silent at `tick` (its process died, or its link is cut)
  and may stand anywhere its plan had it about then. That body is held for good, beside its
  plan, which stays reserved (a robot that is only cut off still drives it). The robots whose
  reserved paths cross the body are returned: they must re-plan. `resume` drops the hold
  again, and so does the robot's next request.
- `late(etas, deadlines)`, `etas_of(moves, ...)`, `Leg.etas`, `etas(robot)`: when the
  planned path really reaches each target, and which deadlines it now misses (a robot that
  will deliver late can release the task while someone else can still make it).
- `confirm(robot)`: the robot has its new path. Until then it may still stand where it
  asked from (the reply can be lost), so that anchor is held too; robots that never confirm
  have it lifted by their next request. A request from a point ahead on the path the robot
  walks (it asks before it gets there) keeps the rest of that path reserved too until then:
  a robot whose reply comes too late drives on along it, and is never where nobody expects.

Robots are keys (ints): agent ids for the service, agent indices for `lifelong()`. Reserved
paths given at construction (other robots nobody re-plans) use negative owners.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field

from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.model import Agent

from .astar import SearchStats, search
from .constraints import At, ConstraintTable, Reservations, copy_reservations
from .paths import Path
from .world import INF, AgentSpec, World, ticks_per_unit

QUICK = 4000  # expansions of the first try at a leg
SIDING_RANGE = 16  # cells (footprint steps) within which a siding is looked for
SIDING_TRIES = 6  # nearest sidings tried in turn
ROOMY_DETOUR = 3  # cells further a siding on open floor may be than the nearest one
BODY = 1 << 40  # the owner of robot k's body hold (`halt`) is BODY + k
OLD = 2 * BODY  # the owner of what robot k's previous path holds until it confirms: OLD + k


def robot_of(owner: int) -> int:
    """The robot a parked owner stands for (BODY + the robot, OLD + the robot, or itself)."""
    return owner % BODY if owner >= BODY else owner


Move = tuple[int, int, int, int, int, int]


def last_at(st: Sequence[tuple[int, int]], anchor: int, tick: int) -> int | None:
    """The last tick <= `tick` at which boundary states `st` have a robot at rest on
    `anchor`: `tick` itself if it waits (or ends) there then, else its last arrival there."""
    i = bisect_right(st, (tick, INF)) - 1
    if i < 0:
        return None
    t_i, a_i = st[i]
    if a_i == anchor and (i + 1 == len(st) or st[i + 1][1] == anchor):
        return tick  # waiting there (or finished there) at `tick`
    while i >= 0:
        if st[i][1] == anchor:
            return st[i][0]
        i -= 1
    return None


@dataclass
class Failure:
    """Why a leg could not be planned now; `holders` are robots parked for good on a target."""

    reason: str
    holders: tuple[int, ...] = ()

    def __bool__(self) -> bool:  # a failure is falsy, a Path truthy
        return False


@dataclass
class Leg:
    """A leg in the service's wire terms: moves `[t0, x0, y0, t1, x1, y1]` in ticks."""

    ok: bool
    moves: list[Move] = field(default_factory=list)
    tick: float = 1.0
    reason: str = ""
    # robots whose reserved paths cross where it stands -> the first tick each is due there
    due: dict[int, int] = field(default_factory=dict)
    etas: list[float] = field(default_factory=list)  # time units each target is reached


def late(etas: Sequence[float | None], deadlines: Sequence[float | None],
         margin: float = 0.0) -> list[int]:
    """Indices of the targets a planned path reaches after their deadline less `margin`, or
    never (ETA None). A robot holding a delivery its path now brings after `t_end` can give
    it up while someone else may still make it; deadline None: no deadline."""
    out = []
    for i, d in enumerate(deadlines):
        if d is None:
            continue
        eta = etas[i] if i < len(etas) else None
        if eta is None or eta > d - margin + 1e-9:
            out.append(i)
    return out


def etas_of(moves: Sequence[Sequence[int]], tick: float, size: int, start: Cell,
            targets: Sequence[Cell], t0: float = 0.0) -> list[float | None]:
    """When a path in wire terms (moves in ticks of `tick` time units, from `start`) first
    stands with each target inside its footprint, in order (None: not reached). For a robot
    that has only the moves of its leg, e.g. to check them against its deadlines."""
    def covers(anchor: Cell, c: Cell) -> bool:
        return anchor[0] <= c[0] < anchor[0] + size and anchor[1] <= c[1] < anchor[1] + size

    stands = [(t0 / tick, tuple(start))]
    for m in moves:
        if (m[1], m[2]) != (m[4], m[5]):
            stands.append((m[3], (m[4], m[5])))
    out: list[float | None] = []
    k = 0
    for c in targets:
        while k < len(stands) and not covers(stands[k][1], tuple(c)):
            k += 1
        out.append(stands[k][0] * tick if k < len(stands) else None)
    return out


@dataclass
class _Robot:
    size: int
    period: int
    states: list[tuple[int, int]]  # committed boundary states (tick, anchor), history included
    arrivals: list[int] = field(default_factory=list)  # tick each target of a leg was reached
    keys: set[int] = field(default_factory=set)  # its reserved t * NC + cell
    edges: set[tuple[int, int, int]] = field(default_factory=set)
    asked: tuple[int, int] | None = None  # (tick, anchor) it asked from, until it confirms
    halted: bool = False
    # the rest of the path it walked, from the point ahead it asked from, until it confirms
    # the new one; and what only that rest holds
    old: Path | None = None
    old_keys: frozenset[int] = frozenset()
    old_edges: frozenset[tuple[int, int, int]] = frozenset()


def walled_in(world: World, spec: AgentSpec, res: Reservations, t: int) -> bool:
    """True when every way to the first target crosses a cell some robot holds for good
    (parked from tick <= t): then no search can succeed before that robot moves on."""
    parked = res.parked
    fp = world.footprints(spec.size)
    nbrs = world.neighbours(spec.size)
    goal, size = spec.goals[0], spec.size

    def free(a: int) -> bool:
        return all(parked.get(c, INF) > t for c in fp[a])

    seen = {spec.start}
    frontier = [spec.start]
    while frontier:
        nxt = []
        for a in frontier:
            if world.reached(a, goal, size):
                return False
            for b in nbrs[a]:
                if b not in seen and free(b):
                    seen.add(b)
                    nxt.append(b)
        frontier = nxt
    return True


def footprint_zone(world: World, cells: set[int], sizes) -> frozenset[int]:
    """Every cell (flat) that a footprint of one of `sizes` covers while it stands on one of
    `cells` (flat): a robot stopped on one of them may block one of those cells."""
    out = set(cells)
    for size in set(sizes):
        if size > 1:
            fp = world.footprints(size)
            for a in world.anchors_over(cells, size):
                out.update(fp[a])
    return frozenset(out)


def open_cells(world: World) -> set[int]:
    """Cells with two free cells on every side (a 5×5 free window around them): a robot
    parked there blocks no aisle, not even for a 2×2 neighbour."""
    f5 = world.fits(5)
    W = world.W
    return {a + 2 * W + 2 for a, ok in enumerate(f5) if ok}


class LegPlanner:
    """Reservations of a fleet and the legs planned against them."""

    def __init__(self, grid: GridMap | World, fleet: Sequence[Agent] = (), *,
                 tpu: int | None = None, reserved: Reservations | None = None,
                 node_limit: int = 30_000, quick: int = QUICK,
                 keep_clear: frozenset[int] = frozenset()) -> None:
        self.world = grid if isinstance(grid, World) else World(grid)
        self.keep_clear = keep_clear  # flat cells (`footprint_zone`) where no leg should end
        self._roomy: set[int] | None = None  # open_cells(world), on first use
        self.tpu = tpu or ticks_per_unit([a.speed for a in fleet] or [1])
        self.reserved = copy_reservations(reserved, self.world.NC)
        self._ext_last = dict(self.reserved.last)  # what reservations given up front hold
        self._last_by: dict[int, dict[int, int]] = {}  # cell -> robot -> last tick it holds it
        self.node_limit = node_limit
        self.quick = quick
        self.robots: dict[int, _Robot] = {}
        self.stats = SearchStats()
        self.calls = 0
        self.failures = 0
        for a in fleet:  # every robot stands on its start until it first moves
            if a.speed < 1 or self.tpu % a.speed:
                raise ValueError(f"agent {a.id}: speed {a.speed} does not divide {self.tpu} "
                                 "ticks per unit")
            self.add(a.id, self.world.flat(tuple(a.pos)), a.size, self.tpu // a.speed)

    # --- robots and where they stand -------------------------------------------------------
    def add(self, key: int, anchor: int, size: int, period: int, tick: int = 0) -> None:
        """A robot standing at `anchor` from `tick` on (held there until it plans)."""
        self.robots[key] = _Robot(size, period, [(tick, anchor)])
        self.reserved.park(key, self.world.footprints(size)[anchor], tick)

    def where(self, key: int) -> tuple[int, int]:
        """(tick, anchor) of the robot's last committed state: it stays there after."""
        return self.robots[key].states[-1]

    def track(self, key: int) -> Path:
        """Everything committed for the robot, as one path (with its targets' arrival ticks)."""
        r = self.robots[key]
        return Path(self.world, list(r.states), r.size, r.period, tuple(r.arrivals))

    def _last_at(self, r: _Robot, anchor: int, tick: int) -> int | None:
        """The last tick <= `tick` at which the robot's plan has it at rest on `anchor`."""
        return last_at(r.states, anchor, tick)

    def release(self, key: int, tick: int) -> None:
        """Forget what the robot holds from `tick` on (its past stays reserved: a request
        computed earlier elsewhere may still be planned against it)."""
        r = self.robots[key]
        res, NC = self.reserved, self.world.NC
        res.unpark(key)
        gone = {k for k in r.keys if k // NC >= tick}
        if gone:
            r.keys -= gone
            res.cells -= gone
        cut = {e for e in r.edges if e[0] >= tick}
        if cut:
            r.edges -= cut
            res.swaps -= cut
        for c in {k % NC for k in gone}:
            by = self._last_by.get(c, {})
            if key in by:
                by[key] = min(by[key], tick - 1)
            res.last[c] = max([self._ext_last.get(c, -1), *by.values()])
        i = bisect_right(r.states, (tick, INF))
        del r.states[max(i, 1):]
        while len(r.arrivals) and r.arrivals[-1] > tick:
            r.arrivals.pop()

    def undo(self, key: int, since: int) -> None:
        """Take back what was committed for the robot after tick `since` (where it stood
        then, at its last state): it is held there again, as before those legs."""
        self.release(key, since)
        t, anchor = self.robots[key].states[-1]
        self.reserved.park(key, self.world.footprints(self.robots[key].size)[anchor], t)

    def stand(self, key: int, anchor: int, tick: int) -> int:
        """The robot stands at `anchor` at `tick` and stays until it plans again: reserve it
        there from the last tick its plan had it there (or from `tick`, if never), releasing
        the rest of its plan. Returns the tick from which it is held there."""
        r = self.robots[key]
        since = self._last_at(r, anchor, tick)
        since = tick if since is None else since
        self.release(key, since)
        t_last, a_last = r.states[-1]
        if a_last == anchor and t_last < since:  # it waited there: hold the wait tick by tick
            self.commit(key, Path(self.world, [(t_last, anchor), (since, anchor)], r.size,
                                  r.period), targets=False)
            return since
        if a_last != anchor:  # somewhere its plan never had it: from `tick` on
            r.states.append((max(since, t_last + 1), anchor))
        t_from = r.states[-1][0]
        self.reserved.park(key, self.world.footprints(r.size)[anchor], t_from)
        return t_from

    def halt(self, key: int, tick: int, slack: int = 0) -> dict[int, int]:
        """The robot went silent at `tick` and stands where its plan had it from `slack` ticks
        before until then, or on the anchor it was moving to: all of that is held for good
        from `tick - slack` on, and its plan stays reserved as it was. Returns the other
        robots whose reserved paths cross the hold from then on, with the first tick each
        is due there (`first_crossings`)."""
        r = self.robots[key]
        st, fp = r.states, self.world.footprints(r.size)
        since = max(0, tick - slack)
        lo = max(0, bisect_right(st, (since, INF)) - 1)
        hi = bisect_right(st, (tick, INF))
        cells = {c for _, a in st[lo: hi + 1] for c in fp[a]}
        if r.old is not None:  # (or it drove on along the path it asked ahead on)
            old = r.old.states
            lo, hi = max(0, bisect_right(old, (since, INF)) - 1), bisect_right(old, (tick, INF))
            cells |= {c for _, a in old[lo: hi + 1] for c in fp[a]}
        if r.asked is not None:  # (or it never got its path, and stands where it asked)
            cells |= set(fp[r.asked[1]])
            since = min(since, r.asked[0])
        r.halted = True
        self.reserved.unpark(BODY + key)
        self.reserved.park(BODY + key, sorted(cells), since)
        return self.first_crossings(key, cells, since)

    def first_crossings(self, key: int, cells, t0: int, t1: float = INF) -> dict[int, int]:
        """The other robots whose reserved paths use one of `cells` at a tick in [t0, t1),
        with the first such tick of each: where `key` stands somewhere its plan did not have
        it, they must re-plan (and stop short of it)."""
        res, NC, own = self.reserved, self.world.NC, self.robots[key].keys
        hits = {t * NC + c for t in range(t0, int(min(t1, res.horizon))) for c in cells}
        hits = {q for q in hits & res.cells if q not in own}
        found: dict[int, int] = {}
        for k, o in self.robots.items():
            if k != key and not hits.isdisjoint(o.keys):
                found[k] = min(hits & o.keys) // NC
        return found

    def resume(self, key: int) -> None:
        """The robot is heard of again where its plan has it: drop its body hold (but for
        where it asked from, while it has not confirmed its path)."""
        r = self.robots[key]
        r.halted = False
        self.reserved.unpark(BODY + key)
        if r.asked is not None:
            self.reserved.park(BODY + key, self.world.footprints(r.size)[r.asked[1]],
                               r.asked[0])

    def confirm(self, key: int) -> None:
        """The robot got its path: it no longer stands where it asked from, nor drives on
        along the path it asked ahead on."""
        r = self.robots.get(key)
        if r is not None and r.asked is not None:
            r.asked = None
            self._drop_old(key)
            if not r.halted:
                self.reserved.unpark(BODY + key)

    def _revert(self, key: int, anchor: int, tick: int) -> None:
        """A request before the robot confirmed the path it asked ahead for: if it still
        walks the old one (this asks again from the same point, or from a point the old
        path has it at), the old path is its plan again. (Only a lost confirmation has it
        on the new path unknown to the planner; a late reply, the common case, on the old
        one, even where the new path passes the same point.)"""
        r = self.robots[key]
        old = r.old
        if old is None:
            return
        self._drop_old(key)
        start = old.start_t
        on_old = last_at(old.states, anchor, tick)
        if r.asked == (tick, anchor) or (on_old is not None and on_old > start):
            self.release(key, start)
            self.commit(key, old, targets=False)

    def _rest_from(self, r: _Robot, anchor: int, tick: int) -> Path | None:
        """The robot's plan from `tick` on, if that has it at `anchor` then and moving on
        after (a request from a point ahead on the path it walks), else None."""
        st = r.states
        if self._last_at(r, anchor, tick) != tick or st[-1][0] <= tick \
                or all(a == anchor for t, a in st if t > tick):
            return None
        rest = [(tick, anchor)] + [s for s in st if s[0] > tick]
        return Path(self.world, rest, r.size, r.period)

    def _keep_old(self, key: int, rest: Path) -> None:
        """Reserve the rest of the robot's previous path (and its end for good) beside the
        new one until it confirms: its reply may come too late, and then it drives on."""
        r, res = self.robots[key], self.reserved
        r.old, r.old_keys, r.old_edges = rest, rest.keys - r.keys, rest.edges - r.edges
        res.cells |= r.old_keys
        res.swaps |= r.old_edges
        res.horizon = max(res.horizon, rest.end + 1)
        res.park(OLD + key, rest.final_cells, rest.end)

    def _drop_old(self, key: int) -> None:
        r, res = self.robots[key], self.reserved
        if r.old_keys or r.old_edges:
            res.cells -= r.old_keys - r.keys
            res.swaps -= r.old_edges - r.edges
            r.old_keys, r.old_edges = frozenset(), frozenset()
        r.old = None
        res.unpark(OLD + key)

    # --- legs ------------------------------------------------------------------------------
    def holders(self, key: int, goals: Sequence[int], t0: int | None = None
                ) -> tuple[int, ...]:
        """Robots (other than `key`) parked for good on every footprint that reaches some
        target: while they stay, no leg through that target exists. With `t0` (a robot
        leaving then that need not stay on its last target), only those parked there by
        the time it could arrive at the earliest: one coming to stay later leaves it time."""
        w, res = self.world, self.reserved
        r = self.robots[key]
        size = r.size
        fp = w.footprints(size)
        parked = {c: robot_of(o) for c, o in res.parked_by.items() if robot_of(o) != key}
        for g in goals:
            owner = parked
            if t0 is not None:
                soonest = t0 + w.hfield(g, size)[r.states[-1][1]] * r.period
                owner = {c: o for c, o in parked.items() if res.parked[c] <= soonest}
            anchors = w.anchors_over((g,), size) if size > 1 else {g}
            found: set[int] = set()
            for a in anchors:
                held = {owner[c] for c in fp[a] if c in owner}
                if not held:
                    break
                found |= held
            else:
                if found:
                    return tuple(sorted(found))
        return ()

    def _free_from(self, size: int, goal: int) -> int:
        """The first tick from which some footprint covering `goal` is used by nobody else."""
        fp = self.world.footprints(size)
        res = self.reserved
        best = INF
        for b in self.world.anchors_over((goal,), size) if size > 1 else {goal}:
            if any(c in res.parked for c in fp[b]):
                continue
            best = min(best, max((res.last.get(c, -1) for c in fp[b]), default=-1) + 1)
        return best

    def plan(self, key: int, goals: Sequence[int], t: int, hold: int = 0,
             node_limit: int | None = None, wait_for_goal: bool = False,
             targets: bool = True, keep: bool = True, ahead_of_stay: bool = False
             ) -> Path | Failure:
        """The robot's leg from where it stands, leaving no earlier than tick `t`, through
        `goals` (flat cells) in order, staying put until tick `hold` first. On success it is
        reserved (and held at its end) and returned, else the robot stays held where it is.
        With `wait_for_goal` it also leaves no earlier than needed to find the (first) goal
        free on arrival, so that the search need not wait on the way. With `targets` False
        the goals are no targets of the robot's (a siding): `track()` lists no arrival.
        With `keep` False the last goal need only be free on arrival, not for good: the
        caller must plan the robot on from there at once (`free_between` tells until when
        it may stay). With `ahead_of_stay` (and `keep` False) robots that come to stay on a
        goal only after the earliest arrival do not hold it (`holders`)."""
        self.calls += 1
        r = self.robots[key]
        w, res = self.world, self.reserved
        t_end, here = r.states[-1]
        t0 = max(t, t_end)
        goals = tuple(goals)
        held = self.holders(key, goals, t0 if ahead_of_stay else None)
        if held:
            self.failures += 1
            return Failure(f"target held by robot {held[0]}", held)
        if wait_for_goal and goals:
            free = self._free_from(r.size, goals[0])
            dist = w.hfield(goals[0], r.size)[here]
            if free < INF and dist < INF:
                t0 = max(t0, free - dist * r.period)
        res.unpark(key)
        spec = AgentSpec(key, here, r.size, r.period, goals, t0)
        table = ConstraintTable(w, r.size, [At(key, here, tt) for tt in range(t0 + 1, hold + 1)],
                                res)
        limit = self.node_limit if node_limit is None else node_limit
        before = self.stats.expanded
        path = search(w, spec, table, None, node_limit=min(self.quick, limit), stats=self.stats,
                      hold=keep)
        if (path is None and limit > self.quick and self.stats.expanded - before >= self.quick
                and goals and not walled_in(w, spec, res, t0)):
            path = search(w, spec, table, None, node_limit=limit, stats=self.stats, hold=keep)
        if path is None:
            self.failures += 1
            res.park(key, w.footprints(r.size)[here], t_end)
            return Failure("no path within the node limit")
        self.commit(key, path, targets)
        return path

    def free_between(self, key: int, anchor: int, t0: int, t1: int) -> bool:
        """Is the robot's footprint at `anchor` used by no other robot at ticks t0..t1?"""
        res, NC, own = self.reserved, self.world.NC, self.robots[key].keys
        for c in self.world.footprints(self.robots[key].size)[anchor]:
            holds = [(res.parked_by[c], res.parked[c])] if c in res.parked_by else []
            holds += res.under.get(c, [])  # (a hold of its own may lie over another's)
            if any(robot_of(o) != key and since <= t1 for o, since in holds):
                return False
            if res.last.get(c, -1) < t0:
                continue
            for t in range(t0, t1 + 1):
                q = t * NC + c
                if q in res.cells and (q not in own or any(
                        q in r.keys for k, r in self.robots.items() if k != key)):
                    return False
        return True

    def commit(self, key: int, path: Path, targets: bool = True) -> None:
        """Reserve `path` (it starts where the robot stands, at or after its last tick) and
        hold its end cell for good: the wait before it is reserved too. Its arrivals are the
        robot's targets' unless `targets` is False."""
        r = self.robots[key]
        t_end, here = r.states[-1]
        states = path.states
        if states[0][0] > t_end:
            states = [(t_end, here)] + states
        elif states[0] != (t_end, here):
            raise ValueError(f"robot {key}: a leg from {states[0]} does not start where it "
                             f"stands ({t_end}, {here})")
        seg = Path(self.world, states, r.size, r.period)
        res = self.reserved
        res.unpark(key)
        res.add_path(key, seg, park=True)
        r.keys |= seg.keys
        r.edges |= seg.edges
        t = seg.start_t
        for cells in seg.occ:
            for c in cells:
                by = self._last_by.setdefault(c, {})
                if by.get(key, -1) < t:
                    by[key] = t
            t += 1
        r.states.extend(states[1:])
        if targets:
            r.arrivals.extend(path.arrivals)

    def step_aside(self, key: int, t: int, avoid: set[int], roomy: set[int] | None = None,
                   tries: int = 6) -> Path | None:
        """Move a waiting robot to one of the nearest anchors whose footprint covers no cell
        of `avoid` (the targets) nor a parked robot (roomy ones first), leaving at `t`."""
        r = self.robots[key]
        w, res = self.world, self.reserved
        _, here = r.states[-1]
        fp = w.footprints(r.size)
        fits = w.fits(r.size)
        near = w.afield(here, r.size)
        roomy = roomy or set()
        cands = sorted((not set(fp[a]) <= roomy, d, a) for a, d in enumerate(near)
                       if 0 < d < INF and fits[a] and not set(fp[a]) & avoid
                       and all(c not in res.parked for c in fp[a]))[:tries]
        for _, _, a in cands:
            leg = self.plan(key, (fp[a][0],), t, node_limit=self.quick * 5, targets=False)
            if leg:
                return leg
        return None

    def siding(self, key: int, t: int) -> Path | None:
        """Move the robot from where its last leg ends, at tick `t`, to the nearest anchor
        whose footprint is out of the keep-clear zone, neither on nor beside a parked robot
        (robots parked side by side box each other in) and crossed by no reserved path after
        the robot could be there (a leg ends where it may stay for good: it would wait to
        arrive until the last of them had passed, and could ask for its next leg only then),
        open floor preferred when it is at most `ROOMY_DETOUR` cells further."""
        r = self.robots[key]
        w, res = self.world, self.reserved
        _, here = r.states[-1]
        fp, fits = w.footprints(r.size), w.fits(r.size)
        if self._roomy is None:
            self._roomy = open_cells(w)
        near = w.afield(here, r.size)
        avoid, roomy = self.keep_clear, self._roomy
        last = res.last
        cands = sorted((d + (0 if set(fp[a]) <= roomy else ROOMY_DETOUR), a)
                       for a, d in enumerate(near)
                       if 0 < d < SIDING_RANGE and fits[a] and avoid.isdisjoint(fp[a])
                       and all(last.get(c, -1) < t + d * r.period for c in fp[a])
                       and all(robot_of(res.parked_by.get(c, key)) == key
                               for c in self._ring(a, r.size)))[:SIDING_TRIES]
        for _, a in cands:
            leg = self.plan(key, (fp[a][0],), t, node_limit=self.quick, targets=False)
            if leg:
                return leg
        return None

    def _ring(self, anchor: int, size: int) -> list[int]:
        """The footprint at `anchor` and every cell next to it (diagonals too)."""
        w = self.world
        x0, y0 = w.xy(anchor)
        return [y * w.W + x for y in range(max(0, y0 - 1), min(w.H, y0 + size + 1))
                for x in range(max(0, x0 - 1), min(w.W, x0 + size + 1))]

    # --- the service's terms: cells and time units -----------------------------------------
    def request(self, key: int, size: int, speed: int, start: Cell, t0: float,
                targets: Sequence[Cell], hold_until: float = 0.0) -> Leg:
        """A robot standing at `start` at time `t0` asks for a path through `targets`,
        staying at `start` until `hold_until` first. Where it stands is reserved first (it may
        have stopped somewhere its last plan did not leave it); what is left of its previous
        path is released."""
        w = self.world
        tick = 1.0 / self.tpu
        if speed < 1 or self.tpu % speed:
            return Leg(False, tick=tick,
                       reason=f"speed {speed} does not divide {self.tpu} ticks per unit")
        for c in (start, *targets):
            if not (0 <= c[0] < w.W and 0 <= c[1] < w.H) or not w.grid.is_free(tuple(c)):
                return Leg(False, tick=tick, reason=f"cell {tuple(c)} is not a free cell")
        a0 = w.flat(start)
        if not w.fits(size)[a0]:
            return Leg(False, tick=tick, reason=f"footprint {size}x{size} at {tuple(start)} "
                                                "is not free")
        tick0 = math.ceil(t0 * self.tpu - 1e-9)
        r = self.robots.get(key)
        rest = None
        if r is not None:  # it says where it stands: that replaces the holds of `halt`
            self._revert(key, a0, tick0)
            r.asked = None  # and of its previous request
            self.resume(key)
        if r is None or r.size != size or r.period != self.tpu // speed:
            if r is not None:
                self.release(key, tick0)
            self.add(key, a0, size, self.tpu // speed, tick0)
            since = tick0
        else:
            rest = self._rest_from(r, a0, tick0)
            since = self.stand(key, a0, tick0)
        hold = math.ceil(hold_until * self.tpu - 1e-9)
        goals = [w.flat(tuple(c)) for c in targets]
        out, aside = self._leg(key, goals, tick0, hold)
        # until it leaves, it stands where it said: robots planned through there must re-plan
        leaves = next((t for t, a in out.states if a != a0), INF) if out else INF
        due = self.first_crossings(key, w.footprints(size)[a0], since, leaves)
        if not out:
            if rest is not None:  # (it drives on along it: nothing else was planned)
                self._keep_old(key, rest)
            return Leg(False, tick=tick, reason=out.reason, due=due)
        r = self.robots[key]
        r.asked = (tick0, a0)  # until it confirms, it may still stand there
        self.reserved.park(BODY + key, w.footprints(size)[a0], tick0)
        if rest is not None:  # (or drive on along the path it asked ahead on)
            self._keep_old(key, rest)
        moves = [(t_dep, *w.xy(u), t_arr, *w.xy(v)) for leg in (out, aside) if leg
                 for t_dep, u, t_arr, v in leg.moves()]
        return Leg(True, moves, tick, due=due,  # type: ignore[arg-type]
                   etas=[a * tick for a in out.arrivals])

    def _leg(self, key: int, goals: list[int], t: int, hold: int
             ) -> tuple[Path | Failure, Path | None]:
        """The leg through `goals` and, when the last one is in the keep-clear zone, the
        siding after it (None if it needs none). With no siding to be had the leg must end
        on its last goal for good, as any leg does."""
        r = self.robots[key]
        if not goals or goals[-1] not in self.keep_clear:
            return self.plan(key, goals, t, hold), None
        before = r.states[-1][0]
        out = self.plan(key, goals, t, hold, keep=False)
        if not out:
            return self.plan(key, goals, t, hold), None
        aside = self.siding(key, out.end)
        if aside is not None:
            return out, aside
        self.undo(key, before)
        return self.plan(key, goals, t, hold), None

    def etas(self, key: int) -> list[float]:
        """Time units at which the robot's committed path reaches each of its targets so far
        (every leg it was given), the planner's real arrivals rather than an estimate."""
        return [a / self.tpu for a in self.robots[key].arrivals]
