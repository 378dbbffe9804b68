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
    n = len(specs)
    lp = LegPlanner(world, reserved=reserved, node_limit=leg_node_limit)
    for k, s in enumerate(specs):
        lp.book.add(k, s.start, s.size, s.period, s.start_t)
    route_len = list(route_len) if route_len is not None else [len(s.goals) for s in specs]
    rel = [list(r) for r in release] if release is not None else [[] for _ in specs]

    def release_of(k: int, i: int) -> int:
        return rel[k][i] if i < len(rel[k]) else 0

    # first legs jointly; of agents whose first targets coincide only one goes first (two
    # agents cannot both end on one cell), the others start with a leg of their own later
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
    solver, note, nodes, generated = "", None, 0, 0
    paths = None
    if first_legs is not None:
        paths, solver, note, nodes, generated = first_legs(firsts,
                                                           copy_reservations(reserved, world.NC))
        if paths is None:
            solver = "legs"
            note = (note + "; " if note else "") + "first legs planned one by one"
    if paths is None:
        nxt = [0] * n
    else:
        for k, p in enumerate(paths):
            lp.book.commit(k, p)

    pending: dict[int, int] = {}  # agent -> tick of its next event (lazy heap below)
    events: list[tuple[int, int]] = []

    def schedule(tick: int, k: int) -> None:
        pending[k] = tick
        heapq.heappush(events, (tick, k))

    logs: dict[tuple[int, int], LegLog] = {}
    ready = [s.start_t for s in specs]  # when each agent may leave for its next target
    for k, s in enumerate(specs):
        if nxt[k]:
            logs[k, 0] = LegLog(s.id, 0, s.start_t, s.start_t)
            ready[k] = max(lp.book.where(k)[0], release_of(k, 0))
        if nxt[k] < len(s.goals):
            schedule(ready[k], k)

    def log_of(k: int) -> LegLog:
        return logs.setdefault((k, nxt[k]), LegLog(specs[k].id, nxt[k], ready[k]))

    def advance(k: int, leg: Path, t: int) -> None:
        """The leg to target nxt[k], planned to leave from tick t: log it, and schedule the
        agent's next leg for when it may leave that target."""
        log_of(k).planned = t
        nxt[k] += 1
        if nxt[k] >= len(specs[k].goals):
            pending.pop(k, None)  # (planned ahead of an event it had)
            return
        ready[k] = max(leg.end, release_of(k, nxt[k] - 1))
        schedule(ready[k], k)

    unfinished: dict[int, str] = {}
    blocked: set[int] = set()  # agents that failed since the last leg was planned
    evasions = [0] * n
    retries = [0] * n
    deferred = [0] * n
    sidings = 0
    avoid = target_zone(world, specs)
    roomy = open_cells(world)

    def give_up(k: int, t: int, why: str) -> None:
        """Skip the rest of the route, still driving to the parking stop if there is one (so
        that the agent does not block a target forever)."""
        unfinished.setdefault(k, why)
        last = len(specs[k].goals) - 1
        if route_len[k] <= last and nxt[k] < last:
            nxt[k], retries[k], deferred[k] = last, 0, 0
            schedule(t, k)

    def aside(j: int, t: int) -> bool:
        nonlocal sidings
        if evasions[j] >= MAX_EVASIONS:
            return False
        leg = lp.step_aside(j, max(t, lp.book.where(j)[0]), avoid, roomy)
        if leg is None:
            return False
        evasions[j] += 1
        sidings += 1
        if nxt[j] < len(specs[j].goals):
            log_of(j).asides += 1
        blocked.clear()
        if nxt[j] < len(specs[j].goals):
            schedule(leg.end, j)
        return True

    ahead_busy = [False]  # a holder planned ahead plans no holders of its own ahead

    def plan_ahead(holders: Sequence[int], t: int) -> bool:
        """Plan now the next leg of holders that wait on a target until a later event, so
        that whoever needs their cell knows when it is free again and can be on its way.
        A leg much longer than its exact length (others not yet planned stand in its way)
        is taken back: the holder then plans at its own time, as it would have."""
        if ahead_busy[0]:
            return False
        ahead_busy[0] = True
        try:
            return any([ahead_of(h, t) for h in holders])  # (each of them, not the first)
        finally:
            ahead_busy[0] = False

    def ahead_of(h: int, t: int) -> bool:
        """Holder h's next leg now, if it has a later event: True when it was planned."""
        th = pending.get(h, -1) if 0 <= h < n else -1
        if th <= t or nxt[h] >= len(specs[h].goals):
            return False
        before = lp.book.where(h)
        size, period = specs[h].size, specs[h].period
        dist = world.hfield(specs[h].goals[nxt[h]], size)[before[1]] * period
        th, leg_h = leg_from(h, th, hurry=True)
        if not leg_h:
            return False
        if leg_h.end - th > dist + max(AHEAD_SLACK * period, dist // 4):
            if relax and pass_through(h, leg_h, th, before):
                return True
            lp.book.undo(h, before[0])
            return False
        advance(h, leg_h, th)
        return True

    def leg_from(k: int, t: int, hurry: bool = False) -> tuple[int, Path | Failure]:
        """Agent k's leg to its next target from tick t (later for a pickup it would reach
        long before `t_start`, unless it `hurry`: others wait for the cell it stands on, and
        a robot leaving just in time kept a shared station from them for as long as its
        next order was off), and the tick it was planned from."""
        goal, spec = specs[k].goals[nxt[k]], specs[k]
        if just_in_time and not hurry and release_of(k, nxt[k]) > t:
            way = world.hfield(goal, spec.size)[lp.book.where(k)[1]] * spec.period
            t = max(t, release_of(k, nxt[k]) - way - JIT_MARGIN * spec.period)
        return t, lp.plan(k, (goal,), t, wait_for_goal=True)

    def pass_through(k: int, leg: Path | None, t: int, before: tuple[int, int],
                     depth: int = 0) -> bool:
        """A leg that arrives late because its target is used after it (others pass over it
        later, and a leg must end where it may stay for good), or none at all because a
        robot comes to stay there later (`leg` None): try instead to arrive as soon as the
        target is free, and leave it by the next leg planned at once, before anyone comes
        by. True when that was done (both legs planned), else `leg` stands."""
        i, spec = nxt[k], specs[k]
        if i + 1 >= len(spec.goals):
            return False
        since, here = before
        dist = world.hfield(spec.goals[i], spec.size)[here] * spec.period
        if leg is not None and leg.end - max(t, since) - dist <= RELAX_AFTER * spec.period:
            return False
        if leg is not None:
            lp.book.undo(k, since)
        first = lp.plan(k, (spec.goals[i],), t, keep=False, ahead_of_stay=leg is None)
        t_next = max(first.end, release_of(k, i)) if first else 0
        # until t_next it stands on the target (unchecked by the next search: check it here;
        # reserving a wait over another's path and taking it back would free their cells)
        if first and (leg is None or first.end < leg.end) \
                and lp.book.free_between(k, first.final, first.end, t_next):
            second = lp.plan(k, (spec.goals[i + 1],), t_next)
            if not second and second.holders and ahead and plan_ahead(second.holders, t):
                second = lp.plan(k, (spec.goals[i + 1],), t_next)
            siding = not second
            if siding:  # its next target is not to be had yet: out of the way meanwhile
                second = lp.step_aside(k, t_next, avoid, roomy)
            if second:
                advance(k, first, t)
                if siding:
                    log_of(k).asides += 1
                elif not (depth < MAX_THROUGH and pass_through(
                        k, second, t_next, (first.end, first.final), depth + 1)):
                    advance(k, second, t_next)  # (unless it passes through its target too)
                return True
        lp.book.undo(k, since)
        if leg is not None:
            lp.book.commit(k, leg)
        return False

    while events:
        t, k = heapq.heappop(events)
        if pending.get(k) != t:
            continue  # superseded
        del pending[k]
        spec = specs[k]
        if deadline is not None and time.perf_counter() > deadline:
            for j in [k, *pending]:
                unfinished.setdefault(j, f"target {nxt[j]}: time limit reached")
            break
        goal = spec.goals[nxt[k]]
        before = lp.book.where(k)
        t_go, leg = leg_from(k, t)
        if not leg and leg.holders and ahead and plan_ahead(leg.holders, t):
            t_go, leg = leg_from(k, t)  # now it knows when they leave
        if leg:
            blocked.clear()
            retries[k] = deferred[k] = 0
            if not (relax and pass_through(k, leg, t_go, before)):
                advance(k, leg, t)
            continue
        assert isinstance(leg, Failure)
        blocked.add(k)
        where = f"target {nxt[k]} {world.xy(goal)}"
        entry = log_of(k)
        if leg.holders and relax and pass_through(k, None, t_go, before):
            blocked.clear()  # (they come to stay later: it is there and gone before)
            retries[k] = deferred[k] = 0
            continue
        if leg.holders:  # its target is held: retry when a holder moves on
            entry.held += 1
            entry.parked_holder |= any(nxt[h] >= route_len[h] for h in leg.holders if 0 <= h < n)
            deferred[k] += 1
            if deferred[k] % SIDING_AFTER == 0 and aside(k, t):
                continue  # holders waiting for this agent's cell can go now
            moving = [pending[h] for h in leg.holders if h in pending]
            if deferred[k] > MAX_DEFERRALS:
                give_up(k, t, f"{where}: held by agent(s) {list(leg.holders)}")
                continue
            if moving:
                schedule(max(t + 1, min(moving)), k)
                continue
        else:
            entry.failed += 1
            retries[k] += 1
            if retries[k] > MAX_RETRIES:
                give_up(k, t, f"{where}: no path after {MAX_RETRIES} tries")
                continue
        later = [tt for tt in pending.values() if tt > t]
        if later and not set(pending) <= blocked:
            schedule(min(later), k)
            continue
        # everyone left is waiting (or nobody else moves again): a deadlock, unless one of
        # them, or a parked agent on k's target, can step aside to a cell no target needs
        zone = target_zone(world, [replace(spec, goals=(goal,))])
        holders = sorted(set(leg.holders) | {j for c, j in lp.reserved.parked_by.items()
                                             if 0 <= j != k and c in zone})
        moved = next((j for j in [*sorted(set(pending) | {k}), *holders] if aside(j, t)), None)
        if moved is not None:
            if moved != k:
                schedule(t + 1, k)
            elif nxt[k] < len(spec.goals) and k not in pending:
                schedule(lp.book.where(k)[0], k)
            continue
        give_up(k, t, f"{where}: no path (its way or target stays held)")
    full = [lp.book.track(k) for k in range(n)]
    return LifelongResult(full, lp.calls, unfinished, solver, note, nodes, generated, lp.stats,
                          sidings, [logs[key] for key in sorted(logs)])
