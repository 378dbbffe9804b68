"""What each robot of a fleet holds, and when: the reservations its legs are planned against.

The book keeps one `Reservations` table (constraints.py: the space-time cells taken, and the
cells held for good from some tick on) and, per robot, the path committed for it and what of
the table that path holds, so that a robot's holds can be taken back without touching anyone
else's. Every leg a robot is given stays reserved, and its last cell is held for good from its
arrival until the robot plans again (the delay τ of lifelong DSFC-HCBS): a leg planned later
avoids everything planned before it, and a robot may always wait where it stands. The search
is the leg planner's (legs.py); this object only books.

Besides the paths, three kinds of holds, each under its own owner in the table:

- where a robot stands (owner: the robot): its last committed state, held for good until it
  plans again. `stand(robot, anchor, tick)`: the robot is at `anchor` from `tick` on,
  whatever its plan said: the rest of its path is released and where it really stands is
  held from the last tick its plan had it there, so a robot that stopped early, or never got
  the reply to a request, is reserved where it is and not where it would have been.
- its body (owner `BODY + robot`): where it asked from, until it confirms the new path (the
  reply can be lost; `confirm`), and, when it went silent (`halt`: its process died, or its
  link is cut), everywhere its plan had it about then, held for good beside its plan, which
  stays reserved (a robot that is only cut off still drives it). `resume` drops the latter
  again, and so does the robot's next request.
- the rest of the path it walks (owner `OLD + robot`), when it asked from a point ahead on
  it: until it confirms the new one it may drive on along the old one (its reply came too
  late), so that stays reserved beside the new path, and is never where nobody expects it.

Robots are keys (ints); reservations given at construction (other robots nobody re-plans)
use negative owners.
"""
from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from .constraints import Reservations, copy_reservations
from .paths import Path
from .world import INF, World

BODY = 1 << 40  # the owner of robot k's body hold (`halt`, where it asked from) is BODY + k
OLD = 2 * BODY  # the owner of what robot k's previous path holds until it confirms: OLD + k


def robot_of(owner: int) -> int:
    """The robot a parked owner stands for (BODY + the robot, OLD + the robot, or itself)."""
    return owner % BODY if owner >= BODY else owner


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
class BookedRobot:
    """One robot's page of the book."""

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


class ReservationBook:
    """The fleet's reservations: one table, and each robot's committed path and holds in it."""

    def __init__(self, world: World, reserved: Reservations | None = None) -> None:
        self.world = world
        self.table = copy_reservations(reserved, world.NC)
        self._ext_last = dict(self.table.last)  # what reservations given up front hold
        self._last_by: dict[int, dict[int, int]] = {}  # cell -> robot -> last tick it holds it
        self.robots: dict[int, BookedRobot] = {}

    # --- robots and where they stand -------------------------------------------------------
    def add(self, key: int, anchor: int, size: int, period: int, tick: int = 0) -> None:
        """A robot standing at `anchor` from `tick` on (held there until it plans)."""
        self.robots[key] = BookedRobot(size, period, [(tick, anchor)])
        self.table.park(key, self.world.footprints(size)[anchor], tick)

    def where(self, key: int) -> tuple[int, int]:
        """(tick, anchor) of the robot's last committed state: it stays there after."""
        return self.robots[key].states[-1]

    def track(self, key: int) -> Path:
        """Everything committed for the robot, as one path (with its targets' arrival ticks)."""
        r = self.robots[key]
        return Path(self.world, list(r.states), r.size, r.period, tuple(r.arrivals))

    def lift(self, key: int) -> None:
        """Lift the robot's hold where it stands (a leg planned from there may leave it)."""
        self.table.unpark(key)

    def hold(self, key: int) -> None:
        """Hold the robot for good where its committed path ends, from then on."""
        r = self.robots[key]
        t, anchor = r.states[-1]
        self.table.park(key, self.world.footprints(r.size)[anchor], t)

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
        res = self.table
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

    def release(self, key: int, tick: int) -> None:
        """Forget what the robot holds from `tick` on (its past stays reserved: a request
        computed earlier elsewhere may still be planned against it)."""
        r = self.robots[key]
        res, NC = self.table, self.world.NC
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
            was = by.get(key)
            if was is not None:
                by[key] = min(was, tick - 1)
                if was < res.last.get(c, -1):
                    continue  # another hold ends later: the cell's last tick stays
            res.last[c] = max([self._ext_last.get(c, -1), *by.values()])
        i = bisect_right(r.states, (tick, INF))
        del r.states[max(i, 1):]
        while len(r.arrivals) and r.arrivals[-1] > tick:
            r.arrivals.pop()

    def undo(self, key: int, since: int) -> None:
        """Take back what was committed for the robot after tick `since` (where it stood
        then, at its last state): it is held there again, as before those legs."""
        self.release(key, since)
        self.hold(key)

    def stand(self, key: int, anchor: int, tick: int) -> int:
        """The robot stands at `anchor` at `tick` and stays until it plans again: reserve it
        there from the last tick its plan had it there (or from `tick`, if never), releasing
        the rest of its plan. Returns the tick from which it is held there."""
        r = self.robots[key]
        since = last_at(r.states, anchor, tick)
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
        self.table.park(key, self.world.footprints(r.size)[anchor], t_from)
        return t_from

    # --- a request and its confirmation ----------------------------------------------------
    def asks_from(self, key: int, anchor: int, tick: int, size: int, period: int
                  ) -> tuple[Path | None, int]:
        """The robot asks for a path from `anchor` at `tick`: it stands there (that replaces
        the holds of `halt` and of its previous request), and a robot of another size or
        period starts a new page. Returns the rest of its plan from there when that goes on
        (it asks from a point ahead on the path it walks: `keep_old` until it confirms), and
        the tick from which it is held there."""
        r = self.robots.get(key)
        if r is not None:
            self._revert(key, anchor, tick)
            r.asked = None
            self.resume(key)
        if r is None or r.size != size or r.period != period:
            if r is not None:
                self.release(key, tick)
            self.add(key, anchor, size, period, tick)
            return None, tick
        rest = self._rest_from(r, anchor, tick)
        return rest, self.stand(key, anchor, tick)

    def answered(self, key: int, anchor: int, tick: int, rest: Path | None) -> None:
        """The robot asking from `anchor` at `tick` was given a path: until it confirms, it
        may still stand there (the reply can be lost), or drive on along `rest`."""
        r = self.robots[key]
        r.asked = (tick, anchor)
        self.table.park(BODY + key, self.world.footprints(r.size)[anchor], tick)
        if rest is not None:
            self.keep_old(key, rest)

    def confirm(self, key: int) -> None:
        """The robot got its path: it no longer stands where it asked from, nor drives on
        along the path it asked ahead on."""
        r = self.robots.get(key)
        if r is not None and r.asked is not None:
            r.asked = None
            self._drop_old(key)
            if not r.halted:
                self.table.unpark(BODY + key)

    def keep_old(self, key: int, rest: Path) -> None:
        """Reserve the rest of the robot's previous path (and its end for good) beside the
        new one until it confirms: its reply may come too late, and then it drives on."""
        r, res = self.robots[key], self.table
        r.old, r.old_keys, r.old_edges = rest, rest.keys - r.keys, rest.edges - r.edges
        res.cells |= r.old_keys
        res.swaps |= r.old_edges
        res.horizon = max(res.horizon, rest.end + 1)
        res.park(OLD + key, rest.final_cells, rest.end)

    def _drop_old(self, key: int) -> None:
        r, res = self.robots[key], self.table
        if r.old_keys or r.old_edges:
            res.cells -= r.old_keys - r.keys
            res.swaps -= r.old_edges - r.edges
            r.old_keys, r.old_edges = frozenset(), frozenset()
        r.old = None
        res.unpark(OLD + key)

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

    def _rest_from(self, r: BookedRobot, anchor: int, tick: int) -> Path | None:
        """The robot's plan from `tick` on, if that has it at `anchor` then and moving on
        after (a request from a point ahead on the path it walks), else None."""
        st = r.states
        if last_at(st, anchor, tick) != tick or st[-1][0] <= tick \
                or all(a == anchor for t, a in st if t > tick):
            return None
        rest = [(tick, anchor)] + [s for s in st if s[0] > tick]
        return Path(self.world, rest, r.size, r.period)

    # --- robots gone silent ----------------------------------------------------------------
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
        self.table.unpark(BODY + key)
        self.table.park(BODY + key, sorted(cells), since)
        return self.first_crossings(key, cells, since)

    def resume(self, key: int) -> None:
        """The robot is heard of again where its plan has it: drop its body hold (but for
        where it asked from, while it has not confirmed its path)."""
        r = self.robots[key]
        r.halted = False
        self.table.unpark(BODY + key)
        if r.asked is not None:
            self.table.park(BODY + key, self.world.footprints(r.size)[r.asked[1]],
                            r.asked[0])

    def first_crossings(self, key: int, cells: Iterable[int], t0: int, t1: float = INF
                        ) -> dict[int, int]:
        """The other robots whose reserved paths use one of `cells` at a tick in [t0, t1),
        with the first such tick of each: where `key` stands somewhere its plan did not have
        it, they must re-plan (and stop short of it)."""
        res, NC, own = self.table, self.world.NC, self.robots[key].keys
        hits = {t * NC + c for t in range(t0, int(min(t1, res.horizon))) for c in cells}
        hits = {q for q in hits & res.cells if q not in own}
        found: dict[int, int] = {}
        if not hits:
            return found
        for k, o in self.robots.items():
            if k != key and not hits.isdisjoint(o.keys):
                found[k] = min(hits & o.keys) // NC
        return found

    # --- what is free, and who holds it ----------------------------------------------------
    def holders(self, key: int, goals: Sequence[int], t0: int | None = None
                ) -> tuple[int, ...]:
        """Robots (other than `key`) parked for good on every footprint that reaches some
        target: while they stay, no leg through that target exists. With `t0` (a robot
        leaving then that need not stay on its last target), only those parked there by
        the time it could arrive at the earliest: one coming to stay later leaves it time."""
        w, res = self.world, self.table
        r = self.robots[key]
        size = r.size
        fp = w.footprints(size)
        by, since = res.parked_by, res.parked
        for g in goals:
            soonest = None if t0 is None else \
                t0 + w.hfield(g, size)[r.states[-1][1]] * r.period
            anchors = w.anchors_over((g,), size) if size > 1 else {g}
            found: set[int] = set()
            for a in anchors:
                held = set()
                for c in fp[a]:
                    o = by.get(c)
                    if o is None or robot_of(o) == key or \
                            (soonest is not None and since[c] > soonest):
                        continue
                    held.add(robot_of(o))
                if not held:
                    break
                found |= held
            else:
                if found:
                    return tuple(sorted(found))
        return ()

    def free_from(self, size: int, goal: int) -> int:
        """The first tick from which some footprint covering `goal` is used by nobody else."""
        fp = self.world.footprints(size)
        res = self.table
        best = INF
        for b in self.world.anchors_over((goal,), size) if size > 1 else {goal}:
            if any(c in res.parked for c in fp[b]):
                continue
            best = min(best, max((res.last.get(c, -1) for c in fp[b]), default=-1) + 1)
        return best

    def free_between(self, key: int, anchor: int, t0: int, t1: int) -> bool:
        """Is the robot's footprint at `anchor` used by no other robot at ticks t0..t1?"""
        res, NC, own = self.table, self.world.NC, self.robots[key].keys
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
