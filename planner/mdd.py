"""Multi-valued decision diagrams: every state an optimal path of one agent can be in, per tick.

CBS uses them to classify conflicts (cardinal when every optimal path of an agent occupies the
conflicting cell at that tick, so a constraint there must raise its cost) and rectangle
reasoning uses their singleton levels and their nodes on the rectangle's borders.
A status at a tick is a boundary state (anchor) or, for a slow agent, a move in progress.
"""
from __future__ import annotations

import numpy as np

from .astar import Heuristic, advance, make_successors
from .constraints import ConstraintTable
from .world import INF, AgentSpec, World


class MDD:
    __slots__ = ("cost", "start_t", "anchors", "mids", "final", "fp", "covers")

    def __init__(self, world: World, spec: AgentSpec, table: ConstraintTable, cost: int) -> None:
        """All optimal paths of cost `cost` (the end tick), under `table`."""
        self.cost = cost
        self.covers: dict[tuple[int, int], bool] = {}
        self.start_t = t0 = spec.start_t
        self.fp = world.footprints(spec.size)
        if spec.unit and len(spec.goals) == 1 and table.res is None:
            self._build_unit(world, spec, table, cost)
            return
        h = Heuristic(world, spec)
        L1 = len(spec.goals) + 1
        n = L1 - 1
        succ = make_successors(world, spec, table, None)
        lab0 = advance(world, spec, spec.start, 0)
        levels: dict[int, set[int]] = {t0: {spec.start * L1 + lab0}}
        children: dict[tuple[int, int], list[tuple[int, int]]] = {}
        for t in range(t0, cost):
            level = levels.get(t)
            if not level:
                continue
            for place in level:
                a, lab = divmod(place, L1)
                kids = []
                for b, tb, nl, _ in succ(a, t, lab):
                    if tb > cost:
                        continue
                    hb = h(b, nl)
                    if hb >= INF or tb + hb > cost:
                        continue
                    pb = b * L1 + nl
                    levels.setdefault(tb, set()).add(pb)
                    kids.append((tb, pb))
                children[(t, place)] = kids
        last = spec.goals[-1] if spec.goals else -1
        goal_level = {pl for pl in levels.get(cost, ()) if pl % L1 == n
                      and (last < 0 or world.reached(pl // L1, last, spec.size))
                      and table.holdable(pl // L1, cost)}
        alive: dict[int, set[int]] = {cost: goal_level}
        for t in range(cost - 1, t0 - 1, -1):
            keep = set()
            for place in levels.get(t, ()):
                for tb, pb in children.get((t, place), ()):
                    if pb in alive.get(tb, ()):
                        keep.add(place)
                        break
            alive[t] = keep
        self.anchors: dict[int, set[int]] = {}
        self.mids: dict[int, set[tuple[int, int]]] = {}
        for t in range(t0, cost + 1):
            self.anchors[t] = {pl // L1 for pl in alive.get(t, ())}
            for place in alive.get(t, ()):
                for tb, pb in children.get((t, place), ()):
                    if tb > t + 1 and pb in alive.get(tb, ()):
                        u, v = place // L1, pb // L1
                        if u != v:
                            for m in range(t + 1, tb):
                                self.mids.setdefault(m, set()).add((u, v))
        finals = self.anchors.get(cost, set())
        self.final = next(iter(finals)) if len(finals) == 1 else -1

    def _build_unit(self, world: World, spec: AgentSpec, table: ConstraintTable,
                    cost: int) -> None:
        """Unit agent, one goal: levels are plain cell sets. Unconstrained at its shortest cost
        the MDD is geometric: cells with d(start, c) + d(c, goal) = cost, by d(start, c)."""
        t0, goal, start = spec.start_t, spec.goals[0], spec.start
        hg = world.hfield(goal, 1)
        self.mids = {}
        unconstrained = not (table.forbid or table.forbid_rest or table.edges or table.landmarks
                             or table.closed or table.min_end)
        if unconstrained and hg[start] == cost - t0:
            ds = world.exact.field(world.xy(start), 1).ravel()
            dg = world.exact.field(world.xy(goal), 1).ravel()
            idx = np.nonzero(ds + dg == cost - t0)[0]
            levels: dict[int, set[int]] = {}
            for c, d in zip(idx.tolist(), ds[idx].astype(np.int64).tolist()):
                levels.setdefault(t0 + d, set()).add(c)
            self.anchors = levels
            self.final = goal
            return
        nbrs = world.neighbours(1)
        moves = world.moves(1)
        cticks = set(table.forbid) | set(table.forbid_rest) | set(table.landmarks)
        closed = table.closed
        rest_ok = table.rest_ok
        edges = table.edges
        fwd: list[set[int]] = [{start}]
        for t in range(t0, cost):
            nxt: set[int] = set()
            t1 = t + 1
            check = t1 in cticks
            slack = cost - t1
            for c in fwd[-1]:
                for b in moves[c]:
                    if b in nxt or hg[b] > slack:
                        continue
                    if check and not rest_ok(b, t1):
                        continue
                    if closed and closed.get(b, INF) <= t1:
                        continue
                    if edges and (t, c, b) in edges:
                        continue
                    nxt.add(b)
            fwd.append(nxt)
        last = fwd[-1]
        alive = {goal} & last if table.holdable(goal, cost) else set()
        levels = {cost: alive}
        for i in range(len(fwd) - 2, -1, -1):
            t = t0 + i
            keep = set()
            for c in fwd[i]:
                for b in moves[c]:
                    if b in alive and not (edges and (t, c, b) in edges):
                        keep.add(c)
                        break
            levels[t] = alive = keep
        self.anchors = levels
        self.final = goal

    @property
    def ok(self) -> bool:
        return bool(self.anchors.get(self.cost))

    def width(self, t: int) -> int:
        if t >= self.cost:
            return 1
        return len(self.anchors.get(t, ())) + len(self.mids.get(t, ()))

    def singleton(self, t: int) -> bool:
        return self.width(t) == 1

    def all_occupy(self, t: int, cell: int) -> bool:
        """Does every optimal path occupy `cell` at tick `t`?"""
        if t >= self.cost:
            t = self.cost
        fp = self.fp
        for a in self.anchors.get(t, ()):
            if cell not in fp[a]:
                return False
        for u, v in self.mids.get(t, ()) if t < self.cost else ():
            if cell not in fp[u] and cell not in fp[v]:
                return False
        return True

    def covers_from(self, t: int, cell: int, nbrs: list[tuple[int, ...]]) -> bool:
        """Unit MDD: does every optimal path cover `cell` at some tick from `t` on (so keeping
        the agent off it from then on raises its cost)? Consecutive levels are taken as linked
        when adjacent (an over-approximation of the MDD's edges, so a "yes" is always right)."""
        key = (t, cell)
        v = self.covers.get(key)
        if v is None:
            v = self.covers[key] = self._covers_from(t, cell, nbrs)
        return v

    def _covers_from(self, t: int, cell: int, nbrs: list[tuple[int, ...]]) -> bool:
        anchors, cost = self.anchors, self.cost
        if t >= cost:
            return cell in anchors.get(cost, ())
        if not any(cell in anchors.get(tt, ()) for tt in range(t, cost + 1)):
            return False
        cur = set(anchors.get(t, ()))
        cur.discard(cell)
        for tt in range(t + 1, cost + 1):
            if not cur:
                return True
            nxt = set()
            for b in anchors.get(tt, ()):
                if b != cell and (b in cur or not cur.isdisjoint(nbrs[b])):
                    nxt.add(b)
            cur = nxt
        return not cur

    def has(self, t: int, anchor: int) -> bool:
        if t >= self.cost:
            return anchor in self.anchors.get(self.cost, ())
        return anchor in self.anchors.get(t, ())


def joint_mdd_breaks(m1: MDD, m2: MDD, nbrs: list[tuple[int, ...]]) -> bool:
    """Unit agents: does every pair of optimal paths (one from each MDD) collide? Walks the
    joint MDD level by level; consecutive MDD nodes are taken as linked when adjacent (an
    over-approximation, so a "yes" is always right). Only the ticks where the two can meet
    (a shared cell, or a possible swap) are walked: before the first of them every pair of
    level nodes is jointly reachable, after the last every surviving pair finishes apart."""
    t0 = max(m1.start_t, m2.start_t)
    T = max(m1.cost, m2.cost)

    def level(m: MDD, t: int):
        return m.anchors.get(m.cost if t >= m.cost else t, ())

    meet = []
    for t in range(t0, T + 1):
        a, b = level(m1, t), level(m2, t)
        if not a.isdisjoint(b):
            meet.append(t)
        elif t < T:
            a1, b1 = level(m1, t + 1), level(m2, t + 1)
            if not a.isdisjoint(b1) and not a1.isdisjoint(b):
                meet.append(t)
    if not meet:
        return False
    ts, te = meet[0], meet[-1]
    cur = {(a, b) for a in level(m1, ts) for b in level(m2, ts) if a != b}
    for t in range(ts, te + 1):
        if not cur:
            return True
        n1, n2 = level(m1, t + 1), level(m2, t + 1)
        go1: dict[int, list[int]] = {}
        go2: dict[int, list[int]] = {}
        nxt = set()
        for a, b in cur:
            g1 = go1.get(a)
            if g1 is None:
                g1 = go1[a] = [x for x in nbrs[a] + (a,) if x in n1]
            g2 = go2.get(b)
            if g2 is None:
                g2 = go2[b] = [x for x in nbrs[b] + (b,) if x in n2]
            for a2 in g1:
                for b2 in g2:
                    if a2 != b2 and not (a2 == b and b2 == a):
                        nxt.add((a2, b2))
        cur = nxt
    return not cur
