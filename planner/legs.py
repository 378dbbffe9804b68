"""The one leg planner: each robot's next leg against every robot's reservations (sans-IO).

A leg is searched (astar.py) against the fleet's reservations and then booked in them
(reservation_book.py: what each robot holds, and when). Three callers share this object:
`lifelong()` (the lifelong mode of `api.plan`, which Exp. 2 uses), the planner service
(`service.py`, a thin asyncio shell answering robots' requests) and the tests.

What it adds to a single-agent search:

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
- the service's terms (cells, time units, moves in ticks): `request` (a robot standing
  somewhere asks for a path: `ReservationBook.asks_from` books where it stands first), and
  `confirm`, `halt`, `resume` (the book's, for the service). `late(etas, deadlines)`,
  `etas_of(moves, ...)`, `Leg.etas`, `etas(robot)`: when the planned path really reaches
  each target, and which deadlines it now misses (a robot that will deliver late can
  release the task while someone else can still make it).

Robots are keys (ints): agent ids for the service, agent indices for `lifelong()`. Reserved
paths given at construction (other robots nobody re-plans) use negative owners.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.model import Agent

from .astar import SearchStats, search
from .constraints import At, ConstraintTable, Reservations
from .paths import Path
from .reservation_book import BookedRobot, ReservationBook, robot_of
from .world import INF, AgentSpec, World, ticks_per_unit

QUICK = 4000  # expansions of the first try at a leg
SIDING_RANGE = 16  # cells (footprint steps) within which a siding is looked for
SIDING_TRIES = 6  # nearest sidings tried in turn
ROOMY_DETOUR = 3  # cells further a siding on open floor may be than the nearest one
Move = tuple[int, int, int, int, int, int]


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
    """Legs searched against a fleet's reservations (`book`) and booked in them."""

    def __init__(self, grid: GridMap | World, fleet: Sequence[Agent] = (), *,
                 tpu: int | None = None, reserved: Reservations | None = None,
                 node_limit: int = 30_000, quick: int = QUICK,
                 keep_clear: frozenset[int] = frozenset()) -> None:
        self.world = grid if isinstance(grid, World) else World(grid)
        self.keep_clear = keep_clear  # flat cells (`footprint_zone`) where no leg should end
        self._roomy: set[int] | None = None  # open_cells(world), on first use
        self.tpu = tpu or ticks_per_unit([a.speed for a in fleet] or [1])
        self.book = ReservationBook(self.world, reserved)
        self.node_limit = node_limit
        self.quick = quick
        self.stats = SearchStats()
        self.calls = 0
        self.failures = 0
        for a in fleet:  # every robot stands on its start until it first moves
            if a.speed < 1 or self.tpu % a.speed:
                raise ValueError(f"agent {a.id}: speed {a.speed} does not divide {self.tpu} "
                                 "ticks per unit")
            self.book.add(a.id, self.world.flat(tuple(a.pos)), a.size, self.tpu // a.speed)

    @property
    def reserved(self) -> Reservations:
        """The table every leg is searched against (the book's)."""
        return self.book.table

    @property
    def robots(self) -> dict[int, BookedRobot]:
        """The robots the planner knows, by key (the book's pages)."""
        return self.book.robots

    # --- legs ------------------------------------------------------------------------------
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
        book = self.book
        r = book.robots[key]
        w, res = self.world, book.table
        t_end, here = r.states[-1]
        t0 = max(t, t_end)
        goals = tuple(goals)
        held = book.holders(key, goals, t0 if ahead_of_stay else None)
        if held:
            self.failures += 1
            return Failure(f"target held by robot {held[0]}", held)
        if wait_for_goal and goals:
            free = book.free_from(r.size, goals[0])
            dist = w.hfield(goals[0], r.size)[here]
            if free < INF and dist < INF:
                t0 = max(t0, free - dist * r.period)
        book.lift(key)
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
            book.hold(key)
            return Failure("no path within the node limit")
        book.commit(key, path, targets)
        return path

    def step_aside(self, key: int, t: int, avoid: set[int], roomy: set[int] | None = None,
                   tries: int = 6) -> Path | None:
        """Move a waiting robot to one of the nearest anchors whose footprint covers no cell
        of `avoid` (the targets) nor a parked robot (roomy ones first), leaving at `t`."""
        r = self.book.robots[key]
        w, res = self.world, self.book.table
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
        r = self.book.robots[key]
        w, res = self.world, self.book.table
        _, here = r.states[-1]
        fp, fits = w.footprints(r.size), w.fits(r.size)
        if self._roomy is None:
            self._roomy = open_cells(w)
        near = w.within(here, r.size, SIDING_RANGE)
        avoid, roomy = self.keep_clear, self._roomy
        last = res.last
        cands = sorted((d + (0 if set(fp[a]) <= roomy else ROOMY_DETOUR), a)
                       for a, d in near.items()
                       if 0 < d and fits[a] and avoid.isdisjoint(fp[a])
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
        rest, since = self.book.asks_from(key, a0, tick0, size, self.tpu // speed)
        hold = math.ceil(hold_until * self.tpu - 1e-9)
        goals = [w.flat(tuple(c)) for c in targets]
        out, aside = self._leg(key, goals, tick0, hold)
        # until it leaves, it stands where it said: robots planned through there must re-plan
        leaves = next((t for t, a in out.states if a != a0), INF) if out else INF
        due = self.book.first_crossings(key, w.footprints(size)[a0], since, leaves)
        if not out:
            if rest is not None:  # (it drives on along it: nothing else was planned)
                self.book.keep_old(key, rest)
            return Leg(False, tick=tick, reason=out.reason, due=due)
        self.book.answered(key, a0, tick0, rest)
        moves = [(t_dep, *w.xy(u), t_arr, *w.xy(v)) for leg in (out, aside) if leg
                 for t_dep, u, t_arr, v in leg.moves()]
        return Leg(True, moves, tick, due=due,  # type: ignore[arg-type]
                   etas=[a * tick for a in out.arrivals])

    def _leg(self, key: int, goals: list[int], t: int, hold: int
             ) -> tuple[Path | Failure, Path | None]:
        """The leg through `goals` and, when the last one is in the keep-clear zone, the
        siding after it (None if it needs none). With no siding to be had the leg must end
        on its last goal for good, as any leg does."""
        r = self.book.robots[key]
        if not goals or goals[-1] not in self.keep_clear:
            return self.plan(key, goals, t, hold), None
        before = r.states[-1][0]
        out = self.plan(key, goals, t, hold, keep=False)
        if not out:
            return self.plan(key, goals, t, hold), None
        aside = self.siding(key, out.end)
        if aside is not None:
            return out, aside
        self.book.undo(key, before)
        return self.plan(key, goals, t, hold), None

    def confirm(self, key: int) -> None:
        """The robot got its path (`ReservationBook.confirm`)."""
        self.book.confirm(key)

    def halt(self, key: int, tick: int, slack: int = 0) -> dict[int, int]:
        """The robot went silent at `tick` (`ReservationBook.halt`): the robots to re-plan."""
        return self.book.halt(key, tick, slack)

    def resume(self, key: int) -> None:
        """The robot is heard of again (`ReservationBook.resume`)."""
        self.book.resume(key)

    def etas(self, key: int) -> list[float]:
        """Time units at which the robot's committed path reaches each of its targets so far
        (every leg it was given), the planner's real arrivals rather than an estimate."""
        return [a / self.tpu for a in self.book.robots[key].arrivals]
