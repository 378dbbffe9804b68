"""Lifelong planning: every agent works through its ordered targets, one leg at a time.

The first legs (start -> first target) are one MAPF instance for the requested solver. After
that, whenever an agent reaches a target its next leg is planned alone by the `LegPlanner`
(legs.py), against every other agent's reserved path: an agent still en route is held on its
path and then, from its arrival on (the delay tau), on its target, until its own next leg is
planned. So legs planned later never conflict with legs planned earlier, and planning
frequency follows the number of targets, not agents x targets.

Release times: an agent does not leave target `i` before its release tick (a pickup is not
served before the task's `t_start`; the agent waits on it, held there). It sets out for a
pickup so as to arrive a little before then, not to stand on it (in others' way) for long.

A leg must end where its agent may stay for good, so it would wait until everyone planned to
pass over its target has passed. Two things keep that from making deliveries late: a leg
held up so passes through instead, its next leg planned at once (so it leaves before they
come); and when a target is held by an agent waiting there for a later event, that agent's
next leg is planned at once, so whoever needs the target can come just after it leaves.

An agent whose next leg cannot be planned yet waits where it is and retries when an agent
holding its target moves on, or else when the next other agent arrives somewhere. Three
things keep a warehouse from deadlocking: an agent that would finish on a cell some agent must
still cover gets a last stop that no footprint of the fleet covers on any target
(`add_parking`); when every agent left is waiting, one of them (or a parked agent sitting on
the blocked agent's target) steps aside to such a cell; and an agent that still cannot go on
gives up the rest of its route and drives to its parking stop. Whatever is given up is
reported in `unfinished`, never dropped silently.
"""
from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from .astar import SearchStats
from .constraints import Reservations, copy_reservations
from .legs import Failure, LegPlanner, footprint_zone, open_cells
from .paths import Path
from .world import INF, AgentSpec, World


def target_zone(world: World, specs: list[AgentSpec]) -> set[int]:
    """Every cell some footprint of the fleet (of any size in it) covers while it stands on
    some agent's target: a robot parked on one of them may block a target for someone."""
    return footprint_zone(world, {g for s in specs for g in s.goals}, [s.size for s in specs])


def add_parking(world: World, specs: list[AgentSpec]) -> list[AgentSpec]:
    """Give every agent that would end on a cell of the target zone (its own last target, or a
    start that is in the zone) a last stop nearby whose footprint, at every anchor that could
    stop over it, touches neither the zone nor another agent's stop: a finished agent stays
    forever, and must not hold a cell others still need."""
    zone = target_zone(world, specs)
    roomy = open_cells(world)
    taken: set[int] = set()
    out = []
    for s in specs:
        fp = world.footprints(s.size)
        if not s.goals and not (set(fp[s.start]) & (zone | taken)):
            taken |= set(fp[s.start])
            out.append(s)
            continue
        end = s.goals[-1] if s.goals else s.start
        dist = world.afield(end, s.size) if s.size > 1 else world.hfield(end, 1)
        fits = world.fits(s.size)
        found = None
        for want_roomy in (True, False):  # open floor first, any free cell if there is none
            best, best_d, best_region = -1, INF, set()
            for a, d in enumerate(dist):
                if d >= best_d or not fits[a] or set(fp[a]) & (zone | taken):
                    continue
                if want_roomy and not set(fp[a]) <= roomy:
                    continue
                # the agent may stop at any anchor covering cell a: all of them must be clear
                region = {c for b in world.anchors_over((a,), s.size) for c in fp[b]}
                if not region & (zone | taken):
                    best, best_d, best_region = a, d, region
            if best >= 0:
                found = (best, best_region)
                break
        if found is None:
            out.append(s)
            continue
        taken |= found[1]
        out.append(replace(s, goals=s.goals + (found[0],)))
    return out


@dataclass
class LegLog:
    """How an agent's leg to one of its targets came about (ticks): the record that execution
    time beyond the path's own length is accounted against."""

    agent: int  # agent id
    target: int  # index into its goals
    ready: int  # the earliest tick it could leave for it (previous arrival, or release)
    planned: int = -1  # the tick the leg that was planned may leave from (-1: never planned)
    held: int = 0  # attempts refused because a robot parked for good holds the target
    failed: int = 0  # attempts that found no path within the node limit
    asides: int = 0  # step-asides it took while waiting for this leg
    parked_holder: bool = False  # a refusal's holder had finished its route


@dataclass
class LifelongResult:
    paths: list[Path]
    replans: int
    unfinished: dict[int, str] = field(default_factory=dict)  # agent index -> why
    initial_solver: str = ""
    initial_note: str | None = None
    nodes: int = 0
    generated: int = 0
    ll: SearchStats = field(default_factory=SearchStats)
    sidings: int = 0
    legs: list[LegLog] = field(default_factory=list)


MAX_EVASIONS = 20  # side-steps per agent to break deadlocks
MAX_RETRIES = 60  # failed searches for one target before the agent gives it up
SIDING_AFTER = 3  # waits for a held target before the waiting agent steps aside
MAX_DEFERRALS = 2000  # waits for a held target before the agent gives it up
JIT_MARGIN = 4  # cells of margin before t_start with which an agent reaches a pickup
MAX_THROUGH = 3  # targets in a row a leg may pass through (each next leg planned at once)
RELAX_AFTER = 4  # cells of waiting for its target after which a leg tries to pass through
AHEAD_SLACK = 4  # cells a leg planned ahead may take beyond its exact length (or a quarter)


def lifelong(world: World, specs: list[AgentSpec], first_legs: Callable | None,
             reserved: Reservations | None = None, leg_node_limit: int = 30_000,
             release: Sequence[Sequence[int]] | None = None,
             route_len: Sequence[int] | None = None,
             deadline: float | None = None, ahead: bool = True, relax: bool = True,
             just_in_time: bool = True) -> LifelongResult:
    """`first_legs(specs_with_one_goal, reservations) -> (paths | None, solver name, note,
    nodes, generated)` plans the first legs jointly (None: every leg one by one; so too when
    it finds none). `release[k][i]`: the tick before which agent k does not leave its target i.
    `route_len[k]`: how many of k's goals are its route (a parking stop may follow); an agent
    that gives up its route still drives there. `deadline` (perf_counter) ends the loop, and
    the targets not reached by then are reported. What keeps execution close to the exact
    estimate (each can be switched off to measure it): `ahead`, a target held by an agent
    waiting there has that agent's next leg planned at once, so the one who needs it comes
    just after; `relax`, a leg kept from its target by others passing over it later passes
    through (its next leg planned at once leaves before they come); `just_in_time`, an
    agent leaves for a pickup so as to reach it shortly before `t_start` instead of standing
    on it (in others' way) until then."""
    loop = Lifelong(world, specs, reserved, leg_node_limit, release, route_len, deadline,
                    ahead=ahead, relax=relax, just_in_time=just_in_time)
    loop.first_legs(first_legs)
    return loop.run()


class Lifelong:
    """One lifelong run: the agents' next legs as events on a heap, each planned by the
    `LegPlanner` when its agent may leave its previous target (`lifelong()` runs it)."""

    def __init__(self, world: World, specs: list[AgentSpec], reserved: Reservations | None,
                 leg_node_limit: int, release: Sequence[Sequence[int]] | None,
                 route_len: Sequence[int] | None, deadline: float | None, *, ahead: bool,
                 relax: bool, just_in_time: bool) -> None:
        self.world, self.specs, self.reserved = world, specs, reserved
        self.n = n = len(specs)
        self.deadline = deadline
        self.ahead, self.relax, self.just_in_time = ahead, relax, just_in_time
        self.lp = lp = LegPlanner(world, reserved=reserved, node_limit=leg_node_limit)
        for k, s in enumerate(specs):
            lp.book.add(k, s.start, s.size, s.period, s.start_t)
        self.route_len = list(route_len) if route_len is not None else \
            [len(s.goals) for s in specs]
        self.rel = [list(r) for r in release] if release is not None else [[] for _ in specs]
        self.nxt = [0] * n  # index of each agent's next target
        self.ready = [s.start_t for s in specs]  # when each may leave for its next target
        self.pending: dict[int, int] = {}  # agent -> tick of its next event (lazy heap below)
        self.events: list[tuple[int, int]] = []
        self.logs: dict[tuple[int, int], LegLog] = {}
        self.unfinished: dict[int, str] = {}
        self.blocked: set[int] = set()  # agents that failed since the last leg was planned
        self.evasions = [0] * n
        self.retries = [0] * n
        self.deferred = [0] * n
        self.sidings = 0
        self.avoid = target_zone(world, specs)
        self.roomy = open_cells(world)
        self._ahead_busy = False  # a holder planned ahead plans no holders of its own ahead
        self.solver, self.note, self.nodes, self.generated = "", None, 0, 0

    def release_of(self, k: int, i: int) -> int:
        """The tick before which agent k does not leave its target i."""
        return self.rel[k][i] if i < len(self.rel[k]) else 0

    # --- the first legs, and the events --------------------------------------------------
    def first_legs(self, first_legs: Callable | None) -> None:
        """Plan the first legs jointly (by `first_legs`, see `lifelong()`) and schedule every
        agent's first event. Of agents whose first targets coincide only one goes first (two
        agents cannot both end on one cell); the others start with a leg of their own later."""
        world, specs, lp = self.world, self.specs, self.lp
        firsts, nxt, claimed = [], [], set()
        for s in specs:
            region = set()
            if s.goals:
                fp = world.footprints(s.size)
                for b in world.anchors_over((s.goals[0],), s.size) or {s.goals[0]}:
                    region.update(fp[b])
            if s.goals and not (region & claimed):
                claimed |= region
                firsts.append(replace(s, goals=s.goals[:1]))
                nxt.append(1)
            else:
                firsts.append(replace(s, goals=()))
                nxt.append(0)
        paths = None
        if first_legs is not None:
            paths, self.solver, self.note, self.nodes, self.generated = first_legs(
                firsts, copy_reservations(self.reserved, world.NC))
            if paths is None:
                self.solver = "legs"
                self.note = (self.note + "; " if self.note else "") + \
                    "first legs planned one by one"
        if paths is None:
            nxt = [0] * self.n
        else:
            for k, p in enumerate(paths):
                lp.book.commit(k, p)
        self.nxt = nxt
        for k, s in enumerate(specs):
            if nxt[k]:
                self.logs[k, 0] = LegLog(s.id, 0, s.start_t, s.start_t)
                self.ready[k] = max(lp.book.where(k)[0], self.release_of(k, 0))
            if nxt[k] < len(s.goals):
                self.schedule(self.ready[k], k)

    def schedule(self, tick: int, k: int) -> None:
        """Agent k's next event is at `tick` (any earlier one it had is superseded)."""
        self.pending[k] = tick
        heapq.heappush(self.events, (tick, k))

    def log_of(self, k: int) -> LegLog:
        """The log of agent k's leg to its next target."""
        nxt = self.nxt[k]
        return self.logs.setdefault((k, nxt), LegLog(self.specs[k].id, nxt, self.ready[k]))

    def advance(self, k: int, leg: Path, t: int) -> None:
        """The leg to target nxt[k], planned to leave from tick t: log it, and schedule the
        agent's next leg for when it may leave that target."""
        self.log_of(k).planned = t
        self.nxt[k] += 1
        nxt = self.nxt[k]
        if nxt >= len(self.specs[k].goals):
            self.pending.pop(k, None)  # (planned ahead of an event it had)
            return
        self.ready[k] = max(leg.end, self.release_of(k, nxt - 1))
        self.schedule(self.ready[k], k)

    def give_up(self, k: int, t: int, why: str) -> None:
        """Skip the rest of the route, still driving to the parking stop if there is one (so
        that the agent does not block a target forever)."""
        self.unfinished.setdefault(k, why)
        last = len(self.specs[k].goals) - 1
        if self.route_len[k] <= last and self.nxt[k] < last:
            self.nxt[k], self.retries[k], self.deferred[k] = last, 0, 0
            self.schedule(t, k)

    def aside(self, j: int, t: int) -> bool:
        """Agent j steps aside to a cell no target needs, leaving at `t`: True if it did."""
        if self.evasions[j] >= MAX_EVASIONS:
            return False
        lp = self.lp
        leg = lp.step_aside(j, max(t, lp.book.where(j)[0]), self.avoid, self.roomy)
        if leg is None:
            return False
        self.evasions[j] += 1
        self.sidings += 1
        has_next = self.nxt[j] < len(self.specs[j].goals)
        if has_next:
            self.log_of(j).asides += 1
        self.blocked.clear()
        if has_next:
            self.schedule(leg.end, j)
        return True

    # --- legs ------------------------------------------------------------------------------
    def leg_from(self, k: int, t: int, hurry: bool = False) -> tuple[int, Path | Failure]:
        """Agent k's leg to its next target from tick t (later for a pickup it would reach
        long before `t_start`, unless it `hurry`: others wait for the cell it stands on, and
        a robot leaving just in time kept a shared station from them for as long as its
        next order was off), and the tick it was planned from."""
        spec = self.specs[k]
        goal = spec.goals[self.nxt[k]]
        release = self.release_of(k, self.nxt[k])
        if self.just_in_time and not hurry and release > t:
            way = self.world.hfield(goal, spec.size)[self.lp.book.where(k)[1]] * spec.period
            t = max(t, release - way - JIT_MARGIN * spec.period)
        return t, self.lp.plan(k, (goal,), t, wait_for_goal=True)

    def plan_ahead(self, holders: Sequence[int], t: int) -> bool:
        """Plan now the next leg of holders that wait on a target until a later event, so
        that whoever needs their cell knows when it is free again and can be on its way.
        A leg much longer than its exact length (others not yet planned stand in its way)
        is taken back: the holder then plans at its own time, as it would have."""
        if self._ahead_busy:
            return False
        self._ahead_busy = True
        try:
            return any([self.ahead_of(h, t) for h in holders])  # (each of them, not the first)
        finally:
            self._ahead_busy = False

    def ahead_of(self, h: int, t: int) -> bool:
        """Holder h's next leg now, if it has a later event: True when it was planned."""
        th = self.pending.get(h, -1) if 0 <= h < self.n else -1
        if th <= t or self.nxt[h] >= len(self.specs[h].goals):
            return False
        spec, lp = self.specs[h], self.lp
        before = lp.book.where(h)
        dist = self.world.hfield(spec.goals[self.nxt[h]], spec.size)[before[1]] * spec.period
        th, leg_h = self.leg_from(h, th, hurry=True)
        if not leg_h:
            return False
        if leg_h.end - th > dist + max(AHEAD_SLACK * spec.period, dist // 4):
            if self.relax and self.pass_through(h, leg_h, th, before):
                return True
            lp.book.undo(h, before[0])
            return False
        self.advance(h, leg_h, th)
        return True

    def pass_through(self, k: int, leg: Path | None, t: int, before: tuple[int, int],
                     depth: int = 0) -> bool:
        """A leg that arrives late because its target is used after it (others pass over it
        later, and a leg must end where it may stay for good), or none at all because a
        robot comes to stay there later (`leg` None): try instead to arrive as soon as the
        target is free, and leave it by the next leg planned at once, before anyone comes
        by. True when that was done (both legs planned), else `leg` stands."""
        i, spec, lp = self.nxt[k], self.specs[k], self.lp
        if i + 1 >= len(spec.goals):
            return False
        since, here = before
        dist = self.world.hfield(spec.goals[i], spec.size)[here] * spec.period
        if leg is not None and leg.end - max(t, since) - dist <= RELAX_AFTER * spec.period:
            return False
        if leg is not None:
            lp.book.undo(k, since)
        first = lp.plan(k, (spec.goals[i],), t, keep=False, ahead_of_stay=leg is None)
        t_next = max(first.end, self.release_of(k, i)) if first else 0
        # until t_next it stands on the target (unchecked by the next search: check it here;
        # reserving a wait over another's path and taking it back would free their cells)
        if first and (leg is None or first.end < leg.end) \
                and lp.book.free_between(k, first.final, first.end, t_next):
            if self._leave_target(k, first, t, t_next, depth):
                return True
        lp.book.undo(k, since)
        if leg is not None:
            lp.book.commit(k, leg)
        return False

    def _leave_target(self, k: int, first: Path, t: int, t_next: int, depth: int) -> bool:
        """`pass_through`'s second leg: from agent k's target (reached by `first`, planned
        from tick t) on to its next target at `t_next` (or aside, if that is not to be had
        yet), itself passing through when it too would arrive late. True when planned."""
        i, spec, lp = self.nxt[k], self.specs[k], self.lp
        second = lp.plan(k, (spec.goals[i + 1],), t_next)
        if not second and second.holders and self.ahead and self.plan_ahead(second.holders, t):
            second = lp.plan(k, (spec.goals[i + 1],), t_next)
        siding = not second
        if siding:  # its next target is not to be had yet: out of the way meanwhile
            second = lp.step_aside(k, t_next, self.avoid, self.roomy)
        if not second:
            return False
        self.advance(k, first, t)
        if siding:
            self.log_of(k).asides += 1
        elif not (depth < MAX_THROUGH and self.pass_through(
                k, second, t_next, (first.end, first.final), depth + 1)):
            self.advance(k, second, t_next)  # (unless it passes through its target too)
        return True

    # --- the loop --------------------------------------------------------------------------
    def run(self) -> LifelongResult:
        """Take events in tick order until none is left (or the deadline passed)."""
        while self.events:
            t, k = heapq.heappop(self.events)
            if self.pending.get(k) != t:
                continue  # superseded
            del self.pending[k]
            if self.deadline is not None and time.perf_counter() > self.deadline:
                for j in [k, *self.pending]:
                    self.unfinished.setdefault(j, f"target {self.nxt[j]}: time limit reached")
                break
            self.step(k, t)
        return self.result()

    def step(self, k: int, t: int) -> None:
        """Agent k's event at tick t: plan its next leg, or find out why it must wait."""
        before = self.lp.book.where(k)
        t_go, leg = self.leg_from(k, t)
        if not leg and leg.holders and self.ahead and self.plan_ahead(leg.holders, t):
            t_go, leg = self.leg_from(k, t)  # now it knows when they leave
        if leg:
            self.blocked.clear()
            self.retries[k] = self.deferred[k] = 0
            if not (self.relax and self.pass_through(k, leg, t_go, before)):
                self.advance(k, leg, t)
            return
        assert isinstance(leg, Failure)
        self.wait(k, t, t_go, before, leg)

    def wait(self, k: int, t: int, t_go: int, before: tuple[int, int], leg: Failure) -> None:
        """Agent k found no leg at tick t: retry when a holder of its target moves on, or
        when the next other agent has an event, or give up; when nobody else moves, break
        the deadlock."""
        self.blocked.add(k)
        goal = self.specs[k].goals[self.nxt[k]]
        where = f"target {self.nxt[k]} {self.world.xy(goal)}"
        entry = self.log_of(k)
        if leg.holders and self.relax and self.pass_through(k, None, t_go, before):
            self.blocked.clear()  # (they come to stay later: it is there and gone before)
            self.retries[k] = self.deferred[k] = 0
            return
        if leg.holders:  # its target is held: retry when a holder moves on
            entry.held += 1
            entry.parked_holder |= any(self.nxt[h] >= self.route_len[h] for h in leg.holders
                                       if 0 <= h < self.n)
            self.deferred[k] += 1
            if self.deferred[k] % SIDING_AFTER == 0 and self.aside(k, t):
                return  # holders waiting for this agent's cell can go now
            moving = [self.pending[h] for h in leg.holders if h in self.pending]
            if self.deferred[k] > MAX_DEFERRALS:
                self.give_up(k, t, f"{where}: held by agent(s) {list(leg.holders)}")
                return
            if moving:
                self.schedule(max(t + 1, min(moving)), k)
                return
        else:
            entry.failed += 1
            self.retries[k] += 1
            if self.retries[k] > MAX_RETRIES:
                self.give_up(k, t, f"{where}: no path after {MAX_RETRIES} tries")
                return
        later = [tt for tt in self.pending.values() if tt > t]
        if later and not set(self.pending) <= self.blocked:
            self.schedule(min(later), k)
            return
        self.break_deadlock(k, t, goal, leg.holders, where)

    def break_deadlock(self, k: int, t: int, goal: int, holders: Sequence[int],
                       where: str) -> None:
        """Everyone left is waiting (or nobody else moves again): a deadlock, unless one of
        them, or a parked agent on k's target, can step aside to a cell no target needs;
        else agent k gives up."""
        spec = self.specs[k]
        zone = target_zone(self.world, [replace(spec, goals=(goal,))])
        holders = sorted(set(holders) | {j for c, j in self.lp.reserved.parked_by.items()
                                         if 0 <= j != k and c in zone})
        moved = next((j for j in [*sorted(set(self.pending) | {k}), *holders]
                      if self.aside(j, t)), None)
        if moved is not None:
            if moved != k:
                self.schedule(t + 1, k)
            elif self.nxt[k] < len(spec.goals) and k not in self.pending:
                self.schedule(self.lp.book.where(k)[0], k)
            return
        self.give_up(k, t, f"{where}: no path (its way or target stays held)")

    def result(self) -> LifelongResult:
        """Every agent's committed track, and how the run went."""
        lp = self.lp
        full = [lp.book.track(k) for k in range(self.n)]
        return LifelongResult(full, lp.calls, self.unfinished, self.solver, self.note,
                              self.nodes, self.generated, lp.stats, self.sidings,
                              [self.logs[key] for key in sorted(self.logs)])
