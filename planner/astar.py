"""Space-time A* for one agent: k×k footprint, `period` ticks per cell, an ordered target list.

A state is `(anchor, tick, label)`, `label` = how many targets are reached. Every action costs
its ticks (a wait 1, a move `period`), so g is the tick itself and f = tick + h, with h the exact
footprint distance to the next target plus an admissible bound on the legs after it. Ties go
to fewer conflicts with the other agents' paths (the conflict avoidance table), then to later
ticks. Beyond the last constrained tick nothing depends on time any more, so states there are
merged per (anchor, label): the search is finite even when the goal is unreachable.

The goal must be holdable: the agent ends at a state from which it may stay forever (no later
constraint or reservation on its footprint). With `w > 1` the search is a focal search (ECBS's
low level): it returns a path of cost <= w * lb with few conflicts, and lb.
"""
from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .constraints import ConstraintTable
from .paths import Path
from .world import INF, AgentSpec, World


@dataclass
class CAT:
    """Conflict avoidance table: other agents' occupied `t * NC + cell`, and parked cells."""

    cells: set[int] = field(default_factory=set)
    parked: dict[int, int] = field(default_factory=dict)
    horizon: int = 0
    swaps: set[tuple[int, int, int]] = field(default_factory=set)  # (t, v, u) of a move u->v

    @classmethod
    def of(cls, paths) -> "CAT":
        ps = [p for p in paths if p is not None]
        cat = cls(set().union(*(p.keys for p in ps)) if ps else set(),
                  swaps=set().union(*(p.redges for p in ps)) if ps else set())
        for p in ps:
            cat._park(p)
        return cat

    def add(self, p) -> None:
        """One more path (the root adds them one by one instead of rebuilding)."""
        self.cells |= p.keys
        self.swaps |= p.redges
        self._park(p)

    def _park(self, p) -> None:
        for c in p.final_cells:
            if self.parked.get(c, INF) > p.end:
                self.parked[c] = p.end
        if p.end + 1 > self.horizon:
            self.horizon = p.end + 1


class Timeout(Exception):
    """The deadline passed inside a search; the caller reports its own best bound."""


@dataclass
class SearchStats:
    expanded: int = 0
    calls: int = 0


class Heuristic:
    """h(anchor, label) for one agent's target list, from exact footprint distance fields."""

    def __init__(self, world: World, spec: AgentSpec) -> None:
        size = spec.size
        self.fields = [world.hfield(g, size) for g in spec.goals]
        n = len(spec.goals)
        tail = [0] * (n + 1)
        for k in range(n - 1, 0, -1):
            prev = spec.goals[k - 1]
            f = self.fields[k]
            anchors = world.anchors_over((prev,), size) or {prev}
            tail[k - 1] = tail[k] + min(f[a] for a in anchors)
        self.tail = tail  # tail[l]: admissible ticks/period after reaching target l
        self.period = spec.period
        self.n = n

    def __call__(self, a: int, label: int) -> int:
        if label >= self.n:
            if not self.n:
                return 0
            d = self.fields[-1][a]  # all visited: it must still end on the last one
            return INF if d >= INF else d * self.period
        d = self.fields[label][a]
        if d >= INF:
            return INF
        return (d + self.tail[label]) * self.period


def advance(world: World, spec: AgentSpec, a: int, label: int) -> int:
    goals = spec.goals
    n = len(goals)
    size = spec.size
    while label < n and world.reached(a, goals[label], size):
        label += 1
    return label


def make_successors(world: World, spec: AgentSpec, table: ConstraintTable, cat: CAT | None):
    """`successors(a, t, label)` yields `(anchor, tick, label, conflicts)` for every legal wait
    or move from boundary state (a, t): footprints free of constraints and reservations at every
    tick of the move, no forbidden edge or swap, positive constraints met at boundaries. Three
    forms, each with the checks of its case inlined (it runs once per expansion): a unit agent
    without reservations, a 1x1 agent of any period, and any footprint."""
    if spec.size == 1 and spec.period == 1 and table.res is None:
        return _unit_successors(world, spec, table, cat)
    if spec.size == 1:
        return _small_successors(world, spec, table, cat)
    return _footprint_successors(world, spec, table, cat)


def _unit_successors(world: World, spec: AgentSpec, table: ConstraintTable, cat: CAT | None):
    """A 1x1 agent of period 1 under constraints only (the CBS low level)."""
    moves = world.moves(1)
    NC = world.NC
    edges = table.edges
    goals = spec.goals
    goals_n = len(goals)
    rest_ok = table.rest_ok
    closed = table.closed
    cat_cells = cat.cells if cat is not None else None
    cat_parked = cat.parked if cat is not None else None
    cat_swaps = cat.swaps if cat is not None and cat.swaps else None
    cticks = set(table.forbid) | set(table.forbid_rest) | set(table.landmarks)
    single_goal = goals_n == 1
    goal0 = goals[0] if goals_n else -1
    fget = table.forbid.get
    rest_ticks = set(table.forbid_rest) | set(table.landmarks)

    def unit_successors(a: int, t: int, lab: int):
        out = []
        t1 = t + 1
        base = t1 * NC
        check = t1 in cticks
        if check:
            # rest_ok inlined: the vertex constraints of the tick, once per expansion
            fb = fget(t1)
            full = t1 in rest_ticks
        for b in moves[a]:
            if check and ((fb is not None and b in fb) or (full and not rest_ok(b, t1))):
                continue
            if closed and closed.get(b, INF) <= t1:
                continue
            if b != a and edges and (t, a, b) in edges:
                continue
            if single_goal:
                nl = 1 if (lab or b == goal0) else 0
            else:
                nl = lab
                while nl < goals_n and goals[nl] == b:
                    nl += 1
            if cat_cells is None:
                c = 0
            else:
                c = 1 if (base + b in cat_cells or cat_parked.get(b, INF) <= t1) else 0
                if cat_swaps is not None and b != a and (t, a, b) in cat_swaps:
                    c += 1  # a swap with another agent's move
            out.append((b, t1, nl, c))
        return out

    return unit_successors


def _small_successors(world: World, spec: AgentSpec, table: ConstraintTable, cat: CAT | None):
    """A 1x1 agent of any period, with or without reservations: both cells are held while
    it moves."""
    p = spec.period
    moves = world.moves(1)
    NC = world.NC
    edges = table.edges
    res = table.res
    res_swaps = res.swaps if res is not None else None
    goals = spec.goals
    goals_n = len(goals)
    rest_ok = table.rest_ok
    landmarks = table.landmarks
    closed = table.closed
    cat_cells = cat.cells if cat is not None else None
    cat_parked = cat.parked if cat is not None else None
    rest_ticks = set(table.forbid_rest) | set(landmarks)
    fget = table.forbid.get
    rcells = res.cells if res is not None else set()
    rpget = res.parked.get if res is not None else (lambda c, d=None: d)

    def small_successors(a: int, t: int, lab: int):
        out = []
        tp = t + p
        for b in moves[a]:
            tb = t + 1 if b == a else tp
            if b != a:
                if edges and (t, a, b) in edges:
                    continue
                if res_swaps and (t, b, a) in res_swaps:
                    continue
                bad = False
                extra = 0
                for m in range(t + 1, tp):  # both cells held while moving
                    f = fget(m)
                    base = m * NC
                    if (m in landmarks or (f is not None and (a in f or b in f))
                            or (closed and (closed.get(a, INF) <= m
                                            or closed.get(b, INF) <= m))
                            or base + a in rcells or base + b in rcells
                            or rpget(a, INF) <= m or rpget(b, INF) <= m):
                        bad = True
                        break
                    if cat_cells is not None and (base + a in cat_cells
                                                  or base + b in cat_cells):
                        extra += 1
                if bad:
                    continue
            f = fget(tb)
            if f is not None and b in f:
                continue
            if closed and closed.get(b, INF) <= tb:
                continue
            if tb * NC + b in rcells or rpget(b, INF) <= tb:
                continue
            if tb in rest_ticks and not rest_ok(b, tb):
                continue
            nl = lab
            while nl < goals_n and goals[nl] == b:
                nl += 1
            c = 0
            if cat_cells is not None:
                c = extra if b != a else 0
                if tb * NC + b in cat_cells or cat_parked.get(b, INF) <= tb:
                    c += 1
            out.append((b, tb, nl, c))
        return out

    return small_successors


def _footprint_successors(world: World, spec: AgentSpec, table: ConstraintTable,
                          cat: CAT | None):
    """A k×k agent (k > 1) of any period: every tick of a move checks both footprints."""
    size, p = spec.size, spec.period
    fp = world.footprints(size)
    nbrs = world.neighbours(size)
    NC = world.NC
    edges = table.edges
    goals = spec.goals
    goals_n = len(goals)
    rest_ok = table.rest_ok
    occupied_ok = table.occupied_ok
    reached = world.reached
    landmarks = table.landmarks
    cat_cells = cat.cells if cat is not None else None
    cat_parked = cat.parked if cat is not None else None

    def conflicts(a: int, t: int) -> int:
        if cat_cells is None:
            return 0
        n = 0
        base = t * NC
        for c in fp[a]:
            if base + c in cat_cells or cat_parked.get(c, INF) <= t:
                n += 1
        return n

    def successors(a: int, t: int, lab: int):
        # wait
        t1 = t + 1
        if rest_ok(a, t1):
            yield a, t1, lab, conflicts(a, t1)
        tp = t + p
        for b in nbrs[a]:
            if (t, a, b) in edges:
                continue
            ok = True
            extra = 0
            for m in range(t + 1, tp):
                if not (occupied_ok(a, m) and occupied_ok(b, m)) or m in landmarks:
                    ok = False
                    break
                if cat_cells is not None:
                    extra += max(conflicts(a, m), conflicts(b, m))
            if not ok:
                continue
            if not rest_ok(b, tp):
                continue
            nl = lab
            while nl < goals_n and reached(b, goals[nl], size):
                nl += 1
            c = conflicts(b, tp)
            if cat_cells is not None:
                c += extra
            yield b, tp, nl, c

    return successors


def search(world: World, spec: AgentSpec, table: ConstraintTable, cat: CAT | None = None,
           w: float = 1.0, node_limit: int = 2_000_000, lb_floor: int = 0,
           stats: SearchStats | None = None, tie_cap: int = 3000, hold: bool = True,
           f_limit: int | None = None, deadline: float | None = None,
           focal_cap: int | float = INF) -> Path | None:
    """The best path (w = 1) or a bounded-suboptimal one (w > 1); None if none exists within
    `node_limit` expansions. The path's `lb` is a lower bound on the optimal cost.
    Raises `Timeout` once `deadline` (a time.perf_counter() instant) has passed."""
    frame = _frame(world, spec, table, cat, hold)
    if frame is None:
        return None
    if stats is not None:
        stats.calls += 1
    came: dict[int, tuple[int, int, int, int]] = {}  # key -> (parent key, t, a, label)
    if w <= 1.0:
        found, expanded = _best_first(frame, came, node_limit,
                                      INF if cat is None else tie_cap,
                                      INF if f_limit is None else f_limit, deadline)
    else:
        found, expanded = _focal(frame, came, w, node_limit, focal_cap, deadline)
    if stats is not None:
        stats.expanded += expanded
    if found is None:
        return None
    key, lb = found
    return _path(world, spec, came, key, max(lb, lb_floor), frame.lab0)


@dataclass
class _Frame:
    """One search's fixed parts, which both of its loops read: the start state and its h,
    the size of the state key (a state's key is `(tick, or horizon + 1 past the horizon) *
    NC * L1 + anchor * L1 + label`), the goal test, the heuristic and the successors."""

    t0: int
    a0: int
    lab0: int
    hs: int
    NC: int
    L1: int
    horizon: int
    me: int  # the MinEnd tick (0: none)
    goals_n: int
    holdable: Callable[[int, int], bool]
    hval: Callable[[int, int, int], int]
    hraw: Callable[[int, int], int]
    successors: Callable


def _frame(world: World, spec: AgentSpec, table: ConstraintTable, cat: CAT | None,
           hold: bool) -> _Frame | None:
    """The search's fixed parts, or None when no path can exist: the start is not allowed,
    every final footprint is taken forever, or no target is reachable."""
    size = spec.size
    fits = world.fits(size)
    # with a MinEnd constraint, label n + 1 marks "complete, but settled here before min_end":
    # such a state is no goal, and only moving off clears it (the cost is the settling tick)
    me = table.min_end if hold else 0
    L1 = len(spec.goals) + (2 if me else 1)
    h = Heuristic(world, spec)
    t0 = spec.start_t
    a0 = spec.start
    lm0 = table.landmarks.get(t0)
    if not fits[a0] or (lm0 is not None and lm0 != a0) or a0 in table.forbid.get(t0, ()):
        return None  # (reservations at the start tick are the agent's own arrival)
    lab0 = advance(world, spec, a0, 0)
    horizon = table.horizon
    if cat is not None and cat.horizon > horizon:
        horizon = cat.horizon
    last_goal = spec.goals[-1] if spec.goals else -1
    reached = world.reached

    def holdable(a: int, t: int) -> bool:
        if not hold:  # a travel time: reaching the last target is enough
            return last_goal < 0 or reached(a, last_goal, size)
        return (last_goal < 0 or reached(a, last_goal, size)) and table.holdable(a, t)

    hold_from = _hold_from(world, spec, table, hold, me)
    if hold_from is None:
        return None
    hval, hraw = _heuristic(world, spec, table, h, hold_from)
    successors = make_successors(world, spec, table, cat)
    hs = hval(a0, lab0, t0)
    if hs >= INF:
        return None
    return _Frame(t0, a0, lab0, hs, world.NC, L1, horizon, me, len(spec.goals), holdable,
                  hval, hraw, successors)


def _hold_from(world: World, spec: AgentSpec, table: ConstraintTable, hold: bool,
               me: int) -> int | None:
    """The first tick from which some final anchor can be held (the end tick is at least
    that), or None when every final footprint is taken forever. Without `hold` (a travel
    time) it bounds nothing; `me` (MinEnd) bounds it from below."""
    res = table.res
    p = spec.period
    size = spec.size
    hold_from = INF
    if spec.goals:
        fits_k = world.fits(size)
        fpk = world.footprints(size)
        last_goal_cell = spec.goals[-1]
        finals = world.anchors_over((last_goal_cell,), size) if size > 1 else {last_goal_cell}
        for a in finals:
            if not fits_k[a]:
                continue
            hf = table.last.get(a, -1) + 1
            if res is not None:
                for c in fpk[a]:
                    if c in res.parked:
                        hf = INF
                        break
                    # moving in holds the cell for the whole move: arrive p ticks after
                    hf = max(hf, res.last.get(c, -1) + p)
            hold_from = min(hold_from, hf)
        if hold_from >= INF and hold:
            return None  # every final footprint is taken forever
        if not hold:
            hold_from = 0
    else:
        hold_from = 0
    if me > hold_from:
        hold_from = me
    return hold_from


def _heuristic(world: World, spec: AgentSpec, table: ConstraintTable, h: Heuristic,
               hold_from: int):
    """`(hval(a, label, t), hraw(a, label))`: f's h (raised to the ticks left until the end
    can be held and until each positive constraint, INF where one cannot be met), and the
    plain distance that breaks ties."""
    size, p = spec.size, spec.period
    landmarks = sorted(table.landmarks.items())
    lm_fields = [(tl, al, world.afield(al, size) if al >= 0 else None) for tl, al in landmarks]
    last_goal_ = spec.goals[-1] if spec.goals else -1
    ends_at = {al: al >= 0 and (last_goal_ < 0 or world.reached(al, last_goal_, size))
               for _, al in landmarks}
    if not lm_fields and len(spec.goals) == 1:
        # one target, no positive constraints: h is the distance field itself (the hot case)
        fld0 = h.fields[0]

        def hval_one(a: int, lab: int, t: int) -> int:
            d = fld0[a]
            if d >= INF:
                return INF
            d *= p
            r = hold_from - t
            return r if r > d else d

        def hraw(a: int, lab: int) -> int:
            return fld0[a] * p

        return hval_one, hraw

    if not lm_fields and h.n > 1:
        # several targets, no positive constraints: `h` inlined (each successor calls it)
        fields, tail, n, fld_last = h.fields, h.tail, h.n, h.fields[-1]

        def hval_many(a: int, lab: int, t: int) -> int:
            if lab >= n:
                d = fld_last[a]
                if d >= INF:
                    return INF
                hv = d * p
            else:
                d = fields[lab][a]
                if d >= INF:
                    return INF
                hv = (d + tail[lab]) * p
                if hv >= INF:
                    return INF
            r = hold_from - t
            return r if r > hv else hv

        return hval_many, h

    def hval(a: int, lab: int, t: int) -> int:
        hv = h(a, lab)
        if hv >= INF:
            return INF
        if hold_from - t > hv:
            hv = hold_from - t
        for tl, al, fld in lm_fields:
            if tl >= t:
                if fld is None:
                    return INF
                d = fld[a] * p
                if d > tl - t:
                    return INF
                if tl - t > hv and not ends_at[al]:
                    hv = tl - t  # it must still be moving then (or it could stop at al)
                break
        return hv

    return hval, h


def _path(world: World, spec: AgentSpec, came: dict[int, tuple[int, int, int, int]],
          key: int, lb: int, lab0: int) -> Path:
    """The path to state `key`, walked back through `came`, with its targets' arrivals."""
    states = []
    labels = []
    k = key
    while k != -1:
        pk, t, a, lab = came[k]
        states.append((t, a))
        labels.append(lab)
        k = pk
    states.reverse()
    labels.reverse()
    arrivals = []
    prev = 0
    for (t, _), lab in zip(states, labels):
        while prev < lab:
            arrivals.append(t)
            prev += 1
    if lab0 > 0:
        arrivals = [spec.start_t] * lab0 + arrivals[lab0:]
    return Path(world, states, spec.size, spec.period, tuple(arrivals), lb=lb)


# The two loops below run once per expansion and per successor: every name they use is a
# local of the loop's function (bound from the frame once), and the state key is computed
# inline, so that no call is added per node.
def _best_first(frame: _Frame, came: dict, node_limit: int, tie_cap: int | float,
                f_cap: int | float, deadline: float | None
                ) -> tuple[tuple[int, int] | None, int]:
    """The optimal search (w = 1): `((goal key, f), expansions)`, or `(None, expansions)`.
    Ties: fewer conflicts, then nearer the target, then later. When one f level floods
    (more than `tie_cap` expansions on it), the rest of that level goes nearest-first
    instead: the order within a level never changes which f is found, only which path."""
    clock = time.perf_counter
    t0, a0, lab0, hs = frame.t0, frame.a0, frame.lab0, frame.hs
    NC, L1, horizon, me, goals_n = frame.NC, frame.L1, frame.horizon, frame.me, frame.goals_n
    holdable, hval, hraw, successors = frame.holdable, frame.hval, frame.hraw, frame.successors
    closed: set[int] = set()
    expanded = 0
    seq = 0
    conflict_first = True
    level_f, level_n = t0 + hs, 0
    openh = [(t0 + hs, 0, hs, -t0, seq, t0, a0, lab0, -1)]
    while openh:
        f = openh[0][0]
        if f > level_f:
            level_f, level_n = f, 0
            if not conflict_first:
                conflict_first = True
                openh = [(e[0], e[3], e[1], e[2]) + e[4:] for e in openh]
                heapq.heapify(openh)
        elif conflict_first and level_n > tie_cap:
            conflict_first = False
            openh = [(e[0], e[2], e[3], e[1]) + e[4:] for e in openh]
            heapq.heapify(openh)
        f, k1, _, k3, _, t, a, lab, pk = heapq.heappop(openh)
        kt = t if t <= horizon else horizon + 1
        key = kt * NC * L1 + a * L1 + lab
        if key in closed:
            continue
        closed.add(key)
        came[key] = (pk, t, a, lab)
        if lab == goals_n and holdable(a, t):
            return (key, f), expanded
        expanded += 1
        level_n += 1
        if expanded > node_limit:
            break
        if deadline is not None and not expanded & 255 and clock() > deadline:
            raise Timeout
        conf = k1 if conflict_first else k3
        for b, tb, nl, c in successors(a, t, lab):
            if me and nl >= goals_n:
                nl = goals_n + 1 if b == a and (lab > goals_n or t < me) else goals_n
            kb = (tb if tb <= horizon else horizon + 1) * NC * L1 + b * L1 + nl
            if kb in closed:
                continue
            hb = hval(b, nl, tb)
            if hb >= INF or tb + hb > f_cap:
                continue
            seq += 1
            if conflict_first:
                heapq.heappush(openh, (tb + hb, conf + c, hraw(b, nl), -tb, seq, tb,
                                       b, nl, key))
            else:
                heapq.heappush(openh, (tb + hb, hraw(b, nl), -tb, conf + c, seq, tb,
                                       b, nl, key))
    return None, expanded


def _focal(frame: _Frame, came: dict, w: float, node_limit: int, focal_cap: int | float,
           deadline: float | None) -> tuple[tuple[int, int] | None, int]:
    """The focal search (w > 1): OPEN by f (for the bound), FOCAL = {f <= w * f_min} by
    conflicts; `((goal key, lower bound), expansions)`, or `(None, expansions)`.
    FOCAL ties: nearer the target, then later (as in the optimal search): a settling tick
    far ahead (MinEnd) makes f equal over a whole region. A region without conflicts that
    cannot reach the goal is flooded up to w * f_min before any state with a conflict is
    taken: past `focal_cap` expansions FOCAL becomes OPEN ordered by f, then conflicts (the
    optimal search's order)."""
    clock = time.perf_counter
    t0, a0, lab0, hs = frame.t0, frame.a0, frame.lab0, frame.hs
    NC, L1, horizon, me, goals_n = frame.NC, frame.L1, frame.horizon, frame.me, frame.goals_n
    holdable, hval, hraw, successors = frame.holdable, frame.hval, frame.hraw, frame.successors
    closed: set[int] = set()
    expanded = 0
    seq = 0
    openf: list = []
    pending: list = []
    focal: list = []
    blind = False
    entry = (t0 + hs, 0, t0, a0, lab0, -1, hraw(a0, lab0))
    heapq.heappush(openf, (entry[0], seq, entry))
    heapq.heappush(focal, (0, entry[0], entry[6], -t0, seq, entry))
    thr = w * entry[0]
    while True:
        while openf:
            f_min, _, e = openf[0]
            kt = e[2] if e[2] <= horizon else horizon + 1
            if kt * NC * L1 + e[3] * L1 + e[4] in closed:
                heapq.heappop(openf)
                continue
            break
        if not openf:
            break
        f_min = openf[0][0]
        nthr = w * f_min
        if nthr > thr and not blind:
            thr = nthr
        while pending and pending[0][0] <= thr:
            _, s2, e = heapq.heappop(pending)
            heapq.heappush(focal, (e[1], e[0], e[6], -e[2], s2, e))
        if not focal:
            # everything open lies above the bound: take the best f
            _, s2, e = heapq.heappop(openf)
            heapq.heappush(focal, (e[1], e[0], e[6], -e[2], s2, e))
        e = heapq.heappop(focal)[-1]
        f, conf, t, a, lab, pk, _ = e
        kt = t if t <= horizon else horizon + 1
        key = kt * NC * L1 + a * L1 + lab
        if key in closed:
            continue
        closed.add(key)
        came[key] = (pk, t, a, lab)
        if lab == goals_n and holdable(a, t):
            return (key, min(f_min, f)), expanded
        expanded += 1
        if expanded > node_limit:
            break
        if deadline is not None and not expanded & 255 and clock() > deadline:
            raise Timeout
        if not blind and expanded > focal_cap:
            blind = True
            thr = -1.0  # nothing goes to `pending` any more
            focal = [(e[0], e[1], e[6], -e[2], s2, e) for _, s2, e in openf]
            heapq.heapify(focal)
            pending = []
        for b, tb, nl, c in successors(a, t, lab):
            if me and nl >= goals_n:
                nl = goals_n + 1 if b == a and (lab > goals_n or t < me) else goals_n
            kb = (tb if tb <= horizon else horizon + 1) * NC * L1 + b * L1 + nl
            if kb in closed:
                continue
            hb = hval(b, nl, tb)
            if hb >= INF:
                continue
            seq += 1
            ne = (tb + hb, conf + c, tb, b, nl, key, hraw(b, nl))
            heapq.heappush(openf, (ne[0], seq, ne))
            if blind:
                heapq.heappush(focal, (ne[0], ne[1], ne[6], -tb, seq, ne))
            elif ne[0] <= thr:
                heapq.heappush(focal, (ne[1], ne[0], ne[6], -tb, seq, ne))
            else:
                heapq.heappush(pending, (ne[0], seq, ne))
    return None, expanded
