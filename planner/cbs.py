"""Conflict-based search for heterogeneous agents: plain CBS, DSFC-HCBS, and focal (ECBS) mode.

DSFC-HCBS = CBS plus the improvements of CBSH2-RTC (Li, Felner, Boyarski, Ma, Koenig et al.),
each a named switch of `Options` (bench/planner.py ablates them):
- `wdg`: the weighted pairwise dependency graph heuristic. For each pair with a cardinal
  conflict (and, with `dependency`, each pair whose joint MDD breaks) a 2-agent CBS under the
  node's constraints (at most `wdg_node_limit` nodes; its lower bound if it runs out) says how
  much the pair's joint cost exceeds their own; memoised by the pair's constraint sets. h is
  the minimum weighted vertex cover of those weights (wdg.py). Nodes are ordered by lb + h,
  h computed when a node is first popped (path-max from the parent until then);
- `target`: a conflict where one agent already settled on its goal splits into "it settles
  after that tick" (MinEnd) and "the other never covers that goal from that tick on";
  `target_all`: that second branch keeps off the goal every agent whose path covers it from
  that tick on (sound: any set of agents may be kept off a goal its agent holds forever), so
  one split settles every later visitor of a goal; `target_forever`: the conflict is cardinal
  when every optimal path of the visitor covers the goal at some tick from then on;
- `prioritize`: cardinal before semi-cardinal before non-cardinal, from MDDs;
- `bypass`: a child with the parent's cost and fewer conflicts hands its paths to the parent;
  `bypass_all`: for target, rectangle and corridor splits too;
- `lifo`: ties on lb + h and conflicts go to the newest node (depth-first along one line of
  splits once the bound has reached the optimum);
- `reuse`: one low-level search, MDD, WDG delta and joint-MDD check per (agent id, constraint
  set), shared by the main search and its WDG pair searches (which replan the same agents
  under the same constraints over and over); `reuse_main`: the main search also takes paths a
  pair search planned (their conflict tie-break saw only the pair);
- `rectangle` (rectangle.py) and `corridor` (corridor.py) reasoning for unit agents;
  `corridor_full`: when an agent starts inside the corridor, the split's range counts the whole
  corridor, not only the part ahead of it (it must back out of the end behind it first);
- `disjoint`: disjoint splitting with conflict forecasting: the positive constraint goes to the
  larger, then faster, then closer-to-goal agent; every other agent gets the implied negative
  constraints, which cover the positive agent's whole footprint area over the whole interval it
  holds it. (Forecasting in *both* branches of a plain split would cut off valid solutions, so
  the interval goes to the implied side of the disjoint split, where it is sound.) Off by
  default: every agent's constraint set changes in one branch, so MDDs and the WDG memo are
  rebuilt for all of them, which costs more than the splits save at 100 agents.
Plain CBS picks the earliest conflict and splits it with one vertex/edge constraint per branch.

With `w > 1` (focal mode, `focal(w)`) the high level is ECBS's: OPEN is ordered by lb + h with
the admissible WDG computed for OPEN's head, so the bound (OPEN's least lb + h) rises as the
search goes, and FOCAL = {cost <= w * bound} is expanded fewest-conflicts first; the low level is
a focal search with the same w (`ll_w`: a smaller one of its own). `repair` first replans conflicting root agents against all the
others; `seed` (off by default) tries prioritized paths against the bound. The result carries
the bound beside the cost, and cost <= w * bound always holds. `focal_lifo`: FOCAL nodes with
equally few conflicts go newest first (depth-first along one line of repairs) rather than
cheapest first, which is shallowest first and spreads the search over a plateau of nodes with
as many conflicts as each other.
"""
from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field, replace

from .astar import CAT, Heuristic, SearchStats, Timeout, advance, search
from .check import input_errors, plan_violation
from .conflicts import (CARDINAL, NON, SEMI, Conflict, all_conflicts, conflicts_of,
                        pair_conflicts)
from .constraints import FOREVER, Area, At, ConstraintTable, Edge, MinEnd, NotAt, Reservations
from .mdd import MDD, joint_mdd_breaks
from .paths import Path
from .prioritized import prioritized
from .corridor import find_corridor
from .rectangle import find_rectangle
from .wdg import min_vertex_cover
from .world import INF, AgentSpec, World


@dataclass(frozen=True)
class Options:
    """Every switch of the solver, by name (bench/planner.py ablates them one by one)."""

    disjoint: bool = False  # disjoint splitting (with conflict forecasting)
    prioritize: bool = True  # cardinal > semi-cardinal > non-cardinal, from MDDs
    bypass: bool = True
    target_forever: bool = True  # a target conflict is cardinal when every optimal path of the
    # other agent covers the goal at some tick from the conflict on, not only at its tick
    bypass_all: bool = True  # bypass on target, rectangle and corridor splits too (the child's
    # paths satisfy the parent's constraints whatever the split was)
    rectangle: bool = True
    corridor: bool = True
    corridor_full: bool = True  # an agent starting inside a corridor: the split counts the
    # whole corridor (it must retreat out of the end behind it), not only the part ahead of it
    target: bool = True  # target reasoning: a conflict on a goal after its agent settled
    target_all: bool = True  # its no-settling-yet branch keeps every agent whose path covers
    # the goal later off it, not only the one in conflict
    wdg: bool = True  # the WDG admissible heuristic (pairwise 2-agent sub-searches)
    wdg_node_limit: int = 4  # high-level nodes a pair's sub-search may expand
    dependency: bool = True  # WDG: also pairs whose joint MDD breaks, not only cardinal ones
    cg: bool = False  # the cardinal-graph heuristic (each cardinal pair weighs 1), where the
    # WDG is off: a WDG pair's own 2-agent search uses it for a tighter bound
    seed: bool = False  # focal mode: accept prioritized paths when they are within w * bound
    repair: bool = True  # focal mode: replan conflicting root agents against all the others
    w: float = 1.0
    ll_w: float | None = None  # focal mode: the low level's own bound (None: w). Below w the
    # high level alone uses the slack, and each low-level search floods a narrower band
    node_limit: int | None = None
    deadline: float | None = None  # a time.perf_counter() instant
    ll_node_limit: int = 1_000_000
    ll_tie_cap: int = 3000  # low level: expansions on one f level before it stops preferring
    # fewer conflicts (a flooded level goes nearest-first)
    ll_focal_cap: int | None = 100_000  # focal low level: expansions before it orders by f,
    # then conflicts (a conflict-free region that cannot reach the goal, e.g. one that must keep
    # off its goal until a late tick, was flooded up to w * f_min first)
    reuse: bool = True  # one low-level search per (agent, constraint set): WDG pair searches
    # and the main search replan the same agents under the same constraints again and again
    reuse_main: bool = True  # the main search, too, takes a path a pair search planned
    lifo: bool = True  # OPEN nodes with equal lb + h and conflicts go newest first: once the
    # bound has reached the optimum, the search follows one line of splits down to a solution
    # instead of widening over the plateau
    focal_lifo: bool = True  # focal mode: among FOCAL nodes with equally few conflicts the newest
    # goes first (depth-first down one line of repairs), not the cheapest (which is the
    # shallowest, so the search went broad over thousands of nodes with as many conflicts)


PLAIN = Options(disjoint=False, prioritize=False, bypass=False, rectangle=False,
                corridor=False, target=False, wdg=False, dependency=False, seed=False,
                repair=False)
DSFC = Options()


def focal(w: float) -> Options:
    """Focal mode's defaults: the earliest conflict (no MDDs per node: focal search expands
    many cheap nodes), target reasoning, and the WDG on OPEN's head for a rising bound. No root
    repair: with FOCAL depth-first, the search's own bypasses clear the root's conflicts sooner
    (300 agents: 246 root conflicts, repair took 15 s to bring them to 16)."""
    return replace(DSFC, w=w, prioritize=False, rectangle=False, corridor=False, repair=False)


SWITCHES = ("disjoint", "prioritize", "bypass", "rectangle", "corridor", "target", "wdg",
            "dependency", "cg", "seed", "repair", "reuse", "reuse_main",
            "target_all", "target_forever", "bypass_all", "corridor_full", "lifo", "focal_lifo")


@dataclass
class Result:
    paths: list[Path] | None
    status: str  # optimal | bounded | timeout | node-limit | infeasible
    cost: int | None
    lower_bound: int
    root_cost: int
    expanded: int = 0
    generated: int = 0
    ll: SearchStats = field(default_factory=SearchStats)
    reason: str = ""  # for infeasible / invalid: why, in one line


class Node:
    """`lb` sums the agents' lower bounds (their costs when optimal); `h` is admissible on top
    of it, so `lb + h` bounds every solution below the node. `h_done`: the WDG was computed
    (until then `h` is inherited from the parent)."""

    __slots__ = ("paths", "cons", "cid", "cost", "lb", "conflicts", "nconf", "depth", "id",
                 "h", "h_done", "picked", "inherited")

    def __init__(self, paths, cons, cid, conflicts, depth, nid, h=0):
        self.paths = paths
        self.cons = cons
        self.cid = cid
        self.conflicts = conflicts
        self.nconf = sum(len(v) for v in conflicts.values())
        self.cost = sum(p.cost for p in paths)
        self.lb = sum(p.lb for p in paths)
        self.depth = depth
        self.id = nid
        self.h = h
        self.h_done = False
        self.picked = None  # per pair: (priority, conflict to split), once classified
        self.inherited = None  # the parent's entries for pairs whose paths and constraints
        # did not change (classification is the costly part of a node)

    @property
    def f(self) -> int:
        return self.lb + self.h


def violates(path: Path, c) -> bool:
    if isinstance(c, Area):
        cells = c.cells
        for t in range(max(c.t0, path.start_t), min(c.t1, max(c.t0, path.end)) + 1):
            occ = path.cells_at(t)
            for x in occ:
                if x in cells:
                    return True
        return False
    if isinstance(c, At):
        return path.anchor_at(c.t) != c.anchor
    if isinstance(c, NotAt):
        return path.anchor_at(c.t) == c.anchor
    if isinstance(c, MinEnd):
        return path.cost <= c.t
    if isinstance(c, Edge):
        if path.size == 1 and path.period == 1:
            return (c.t, c.u, c.v) in path.edges
        return (path.anchor_at(c.t) == c.u and path.anchor_at(c.t + path.period) == c.v
                and c.u != c.v and path.anchor_at(c.t + 1) == (-1 if path.period > 1 else c.v))
    raise TypeError(c)


@dataclass
class Memo:
    """What one search and its WDG pair searches share, keyed by `CBS.key` (with `reuse`, an
    agent's id and constraint set): a pair search replans, classifies and checks the same
    agents under the same constraints as the main search, again and again."""

    planned: dict = field(default_factory=dict)  # key -> (optimal path or None, by a pair?)
    mdds: dict = field(default_factory=dict)  # (key, end) -> MDD
    wdg: dict = field(default_factory=dict)  # (key i, key j) -> the pair's extra cost
    dep: dict = field(default_factory=dict)  # (key i, end, key j, end) -> joint MDD breaks
    travel: dict = field(default_factory=dict)  # corridor reasoning's travel times


class CBS:
    """One search. `initial`: constraints each agent starts with, and `root_paths` optimal
    paths under them (a WDG pair sub-search starts from its parent node's state)."""

    def __init__(self, world: World, specs: list[AgentSpec], reserved: Reservations | None = None,
                 options: Options = DSFC, initial: list[tuple] | None = None,
                 root_paths: list[Path] | None = None, memo: Memo | None = None) -> None:
        self.world = world
        self.specs = specs
        self.reserved = reserved
        self.opt = options
        self.initial = initial
        self.root_paths = root_paths
        self._tables: dict[tuple[int, int], ConstraintTable] = {}
        self._keys: dict[tuple[int, int], tuple] = {}
        self.memo = memo if memo is not None else Memo()
        self._seed: tuple[list[Path], int] | None = None
        self._next_cid = 0
        self._next_id = 0
        self.ll = SearchStats()
        self.generated = 0

    # --- helpers ------------------------------------------------------------------------------
    def key(self, k: int, cons: tuple, cid: int) -> tuple:
        """What agent k's searches depend on: with `reuse` its id and constraint set (the same
        in every node and pair search that holds it), else this search's (k, cid)."""
        key = self._keys.get((k, cid))
        if key is None:
            key = (self.specs[k].id, frozenset(cons)) if self.opt.reuse else (k, cid)
            if len(self._keys) > 50_000:
                self._keys.clear()
            self._keys[(k, cid)] = key
        return key

    def table(self, k: int, cons: tuple, cid: int) -> ConstraintTable:
        key = (k, cid)
        t = self._tables.get(key)
        if t is None:
            t = ConstraintTable(self.world, self.specs[k].size, cons, self.reserved)
            if len(self._tables) > 20000:
                self._tables.clear()
            self._tables[key] = t
        return t

    def mdd(self, node: Node, k: int) -> MDD:
        p = node.paths[k]
        key = (self.key(k, node.cons[k], node.cid[k]), p.end)
        mdds = self.memo.mdds
        m = mdds.get(key)
        if m is None:
            m = MDD(self.world, self.specs[k], self.table(k, node.cons[k], node.cid[k]), p.end)
            if len(mdds) > 20000:
                mdds.clear()
            mdds[key] = m
        return m

    def new_cid(self) -> int:
        self._next_cid += 1
        return self._next_cid

    def plan(self, k: int, paths: list, cons: tuple, cid: int, lb_floor: int = 0,
             cat: CAT | None = None) -> Path | None:
        opt = self.opt
        key = None
        planned = self.memo.planned
        ll_w = opt.w if opt.ll_w is None else min(opt.ll_w, opt.w)
        if opt.reuse and ll_w <= 1.0:
            # every optimal path under the same constraints costs the same; only the conflict
            # tie-break (the CAT) differs
            key = self.key(k, cons, cid)
            hit = planned.get(key)
            if hit is not None and (self.initial is not None or opt.reuse_main or not hit[1]):
                return hit[0]
        if cat is None:
            cat = CAT.of(p for j, p in enumerate(paths) if j != k)
        p = search(self.world, self.specs[k], self.table(k, cons, cid), cat, w=ll_w,
                   node_limit=opt.ll_node_limit, lb_floor=lb_floor, stats=self.ll,
                   deadline=opt.deadline, tie_cap=opt.ll_tie_cap,
                   focal_cap=INF if opt.ll_focal_cap is None else opt.ll_focal_cap)
        if key is not None:
            if len(planned) > 100_000:
                planned.clear()
            planned[key] = (p, self.initial is not None)
        return p

    def node(self, paths, cons, cid, conflicts, depth) -> Node:
        self._next_id += 1
        self.generated += 1
        return Node(paths, cons, cid, conflicts, depth, self._next_id)

    # --- conflict choice ----------------------------------------------------------------------
    def classify(self, node: Node, c: Conflict) -> int:
        m1, m2 = self.mdd(node, c.a1), self.mdd(node, c.a2)
        if c.kind == "vertex":
            k1 = m1.all_occupy(c.t, c.cell)
            k2 = m2.all_occupy(c.t, c.cell)
        else:
            k1 = m1.singleton(c.t) and m1.singleton(c.t + 1)
            k2 = m2.singleton(c.t) and m2.singleton(c.t + 1)
        return int(k1) + int(k2)

    def target_conflict(self, node: Node, c: Conflict, classify: bool = True
                        ) -> Conflict | None:
        """A conflict where one agent already settled on its goal for good: either it settles
        later than the conflict tick, or the other never covers that goal from then on."""
        for x, y in ((c.a1, c.a2), (c.a2, c.a1)):
            sx = self.specs[x]
            if not sx.goals:
                continue
            g = sx.goals[-1]
            Px = node.paths[x]
            if Px.cost > c.t or g not in node.paths[y].cells_at(c.t):
                continue
            pr = SEMI
            if classify:
                my = self.mdd(node, y)
                if self.opt.target_forever and self.specs[y].unit and not my.mids:
                    hit = my.covers_from(c.t, g, self.world.neighbours(1))
                else:
                    hit = my.all_occupy(c.t, g)
                pr = CARDINAL if hit else SEMI
            cx, cy = (MinEnd(x, c.t),), (Area(y, (g,), c.t, FOREVER),)
            c1, c2 = (cx, cy) if x == c.a1 else (cy, cx)
            return Conflict(c.a1, c.a2, c.t, "target", cell=g, priority=pr, c1=c1, c2=c2)
        return None

    def pick(self, node: Node) -> dict:
        """Per conflicting pair, the conflict to split on and its priority (cached on the
        node: the WDG uses the cardinal pairs, the split the best one)."""
        if node.picked is not None:
            return node.picked
        deadline = self.opt.deadline
        out = {}
        old = node.inherited or {}
        for (i, j), cs in node.conflicts.items():
            v = old.get((i, j))
            if v is not None:
                out[(i, j)] = v
                continue
            if deadline is not None and time.perf_counter() > deadline:
                raise Timeout
            out[(i, j)] = self.pick_pair(node, i, j, cs)
        node.picked = out
        node.inherited = None
        return out

    def pick_pair(self, node: Node, i: int, j: int, cs: list[Conflict]) -> tuple[int, Conflict]:
        opt = self.opt
        unit = self.specs[i].unit and self.specs[j].unit
        best, best_key = None, None
        for ci, c in enumerate(cs):
            if ci >= 3 and not (opt.wdg and best[0] < CARDINAL):
                break  # beyond the first three, only looking for a cardinal one (WDG)
            cand, pr = c, NON
            if opt.target and c.kind == "vertex":
                tc = self.target_conflict(node, c)
                if tc is not None:
                    cand, pr = tc, tc.priority
            if cand is c and (opt.prioritize or opt.wdg):
                pr = self.classify(node, c)
            if cand is c and opt.rectangle and unit and c.kind == "vertex" and ci < 3:
                r = find_rectangle(c, node.paths[i], node.paths[j], self.mdd(node, i),
                                   self.mdd(node, j), self.world.W)
                if r is not None and r.priority >= pr:
                    cand, pr = r, r.priority
            key = (-pr, 0 if cand.kind in ("rect", "target") else 1, c.t)
            if best_key is None or key < best_key:
                best, best_key = (pr, cand), key
            if pr == CARDINAL and cand.kind != "vertex" and cand.kind != "edge":
                break
        return best

    def choose(self, node: Node) -> Conflict:
        opt = self.opt
        if not opt.prioritize and not opt.rectangle:
            # the earliest conflict; no MDDs (focal mode's default: its nodes are many)
            c = min((cs[0] for cs in node.conflicts.values()), key=lambda c: (c.t, c.a1, c.a2))
            if opt.target and c.kind == "vertex":
                return self.target_conflict(node, c, classify=False) or c
            return c
        picked = self.pick(node)
        pr, chosen = min(picked.values(), key=lambda pc: (
            -pc[0], 0 if pc[1].kind in ("rect", "target") else 1, pc[1].t, pc[1].a1, pc[1].a2))
        if self.opt.corridor and chosen.kind in ("vertex", "edge") \
                and self.specs[chosen.a1].unit and self.specs[chosen.a2].unit:
            chosen.priority = pr
            i, j = chosen.a1, chosen.a2
            cor = find_corridor(self.world, chosen, self.specs, node.paths, node.cons,
                                deadline=self.opt.deadline, memo=self.memo.travel,
                                full_length=self.opt.corridor_full,
                                keys=(self.key(i, node.cons[i], node.cid[i]),
                                      self.key(j, node.cons[j], node.cid[j])))
            if cor is not None:
                return cor
        return chosen

    # --- the WDG heuristic --------------------------------------------------------------------
    def pair_delta(self, node: Node, i: int, j: int) -> int:
        """How much more the pair's optimal joint cost is than the sum of their optimal costs
        under this node's constraints (a 2-agent CBS; its lower bound if it runs out of nodes).
        Memoised by the two agents' constraint sets."""
        key = (self.key(i, node.cons[i], node.cid[i]), self.key(j, node.cons[j], node.cid[j]))
        memo = self.memo.wdg
        v = memo.get(key)
        if v is not None:
            return v
        opt = self.opt
        sub = CBS(self.world, [self.specs[i], self.specs[j]], self.reserved,
                  replace(opt, wdg=False, cg=True, w=1.0, node_limit=opt.wdg_node_limit),
                  initial=[node.cons[i], node.cons[j]],
                  root_paths=[p if p.cost == p.lb else None
                              for p in (node.paths[i], node.paths[j])],
                  memo=self.memo if opt.reuse else None)
        r = sub.search()
        self.ll.expanded += sub.ll.expanded
        self.ll.calls += sub.ll.calls
        if r.status == "infeasible":
            v = INF
        else:
            v = max(0, (r.cost if r.status == "optimal" else r.lower_bound) - r.root_cost)
        if len(memo) > 200_000:
            memo.clear()
        memo[key] = v
        return v

    def dependent(self, node: Node, i: int, j: int) -> bool:
        """Do the pair's MDDs admit no pair of conflict-free paths (their joint MDD breaks)?
        Then their joint cost exceeds the sum, as for a cardinal conflict."""
        key = (self.key(i, node.cons[i], node.cid[i]), node.paths[i].end,
               self.key(j, node.cons[j], node.cid[j]), node.paths[j].end)
        dep = self.memo.dep
        v = dep.get(key)
        if v is None:
            if len(dep) > 200_000:
                dep.clear()
            v = dep[key] = joint_mdd_breaks(self.mdd(node, i), self.mdd(node, j),
                                            self.world.neighbours(1))
        return v

    def heuristic(self, node: Node) -> int:
        if not node.conflicts:
            return 0
        focal = self.opt.w > 1.0
        picked = node.picked if node.picked is not None or focal else self.pick(node)
        weights = {}
        unit = [s.unit and len(s.goals) == 1 for s in self.specs]
        deadline = self.opt.deadline
        paths = node.paths
        for (i, j), cs in node.conflicts.items():
            if deadline is not None and time.perf_counter() > deadline:
                raise Timeout
            if focal and (paths[i].cost != paths[i].lb or paths[j].cost != paths[j].lb):
                continue  # focal mode: only pairs on optimal paths (their MDDs are exact)
            pr = picked[(i, j)][0] if picked is not None else self.pick_pair(node, i, j, cs)[0]
            if not self.opt.wdg:
                if pr == CARDINAL:
                    weights[(i, j)] = 1
                continue
            if pr == CARDINAL or (self.opt.dependency and unit[i] and unit[j]
                                  and self.dependent(node, i, j)):
                d = self.pair_delta(node, i, j)
                if d >= INF:
                    return INF
                if d > 0:
                    weights[(i, j)] = d
        return min_vertex_cover(weights) if weights else 0

    # --- branching ----------------------------------------------------------------------------
    def positive_agent(self, node: Node, c: Conflict) -> int:
        def rank(k):
            s = self.specs[k]
            return (-s.size, s.period, max(0, node.paths[k].end - c.t), k)
        return min((c.a1, c.a2), key=rank)

    def target_branches(self, node: Node, c: Conflict) -> list[dict[int, tuple]]:
        """Either the settled agent settles after tick t, or nobody covers its goal from t on
        (it stays there): the second branch keeps off the goal every agent whose path covers
        it from t on, not only the one in conflict (any subset keeps the split complete)."""
        (y, (keep,)), (x, settle) = ((c.a2, c.c2), (c.a1, c.c1)) \
            if isinstance(c.c1[0], MinEnd) else ((c.a1, c.c1), (c.a2, c.c2))
        g, t = keep.cells[0], keep.t0
        off = {y: (keep,)}
        for z, P in enumerate(node.paths):
            if z != x and z != y and (P.last_at.get(g, -1) >= t or g in P.final_cells):
                off[z] = (Area(z, (g,), t, FOREVER),)
        return [{x: settle}, off] if x == c.a1 else [off, {x: settle}]

    def disjoint_split(self, node: Node, c: Conflict):
        """(agent, positive constraints, implied negatives for each other agent as factories,
        the negative constraint for the agent)."""
        i = self.positive_agent(node, c)
        P = node.paths[i]
        fp = self.world.footprints(self.specs[i].size)
        if c.kind == "edge":
            u, v = c.e1 if i == c.a1 else (c.e1[1], c.e1[0])
            pos = (At(i, u, c.t), At(i, v, c.t + 1))
            others = lambda k: (Area(k, (u,), c.t, c.t), Area(k, (v,), c.t + 1, c.t + 1),
                                Edge(k, v, u, c.t))
            return i, pos, others, (Edge(i, u, v, c.t),)
        a = P.anchor_at(c.t)
        if a >= 0:
            t = min(c.t, max(P.end, c.t))
            cells = fp[a]
            return (i, (At(i, a, t),), lambda k: (Area(k, cells, t, t),), (NotAt(i, a, t),))
        t0, u, t1, v = P.move_at(c.t)
        both = tuple(sorted(set(fp[u]) | set(fp[v])))
        pos = (At(i, u, t0), At(i, v, t1))
        others = lambda k: (Area(k, fp[u], t0, t0), Area(k, both, t0 + 1, t1 - 1),
                            Area(k, fp[v], t1, t1))
        return i, pos, others, (Edge(i, u, v, t0),)

    def branches(self, node: Node, c: Conflict) -> list[dict[int, tuple]]:
        if c.kind == "target" and self.opt.target_all:
            return self.target_branches(node, c)
        if c.kind in ("rect", "corridor", "target"):
            return [{c.a1: c.c1}, {c.a2: c.c2}]
        if self.opt.disjoint:
            i, pos, others, neg = self.disjoint_split(node, c)
            plus = {i: pos}
            for k in range(len(self.specs)):
                if k != i:
                    plus[k] = others(k)
            return [plus, {i: neg}]
        if c.kind == "edge":
            u, v = c.e1
            return [{c.a1: (Edge(c.a1, u, v, c.t),)}, {c.a2: (Edge(c.a2, v, u, c.t),)}]
        return [{c.a1: (Area(c.a1, (c.cell,), c.t, c.t),)},
                {c.a2: (Area(c.a2, (c.cell,), c.t, c.t),)}]

    def child(self, node: Node, add: dict[int, tuple]) -> Node | None:
        paths = list(node.paths)
        cons = list(node.cons)
        cid = list(node.cid)
        replan = []
        for k, extra in add.items():
            cons[k] = cons[k] + extra
            cid[k] = self.new_cid()
            if any(violates(paths[k], x) for x in extra):
                replan.append(k)
        for k in replan:
            p = self.plan(k, paths, cons[k], cid[k], lb_floor=paths[k].lb)
            if p is None:
                return None
            paths[k] = p
        conflicts = dict(node.conflicts)
        for k in replan:
            conflicts_of(k, paths, conflicts)
        ch = self.node(paths, cons, cid, conflicts, node.depth + 1)
        ch.h = max(0, node.f - ch.lb)  # path-max: the parent's bound holds below it
        if node.picked is not None:
            ch.inherited = {pr: v for pr, v in node.picked.items()
                            if pr[0] not in add and pr[1] not in add}
        return ch

    # --- search -------------------------------------------------------------------------------
    def solve(self) -> Result:
        """The search, with the input checked first and the plan checked last."""
        errs = input_errors(self.world, self.specs, stays=True)
        if errs:
            return Result(None, "infeasible", None, 0, 0, 0, 0, self.ll, reason=errs[0])
        r = self.search()
        if r.paths is not None:
            bad = plan_violation(self.world, self.specs, r.paths)
            if bad is not None:
                return Result(None, "invalid", None, r.lower_bound, r.root_cost, r.expanded,
                              r.generated, r.ll, reason=f"plan rejected by the validator: {bad}")
        return r

    def search(self) -> Result:
        n = len(self.specs)
        paths: list = [None] * n
        cons: list[tuple] = [tuple(c) for c in self.initial] if self.initial else [()] * n
        cid = [0] * n
        box = {"lb": 0, "expanded": 0, "root": 0}
        self._seed = None
        try:
            box["lb"] = self.distance_bound()
            if self.opt.w > 1.0 and self.opt.seed and self.initial is None:
                self._seed = self.seed(box)
                if self._seed is not None and self._seed[1] <= self.opt.w * box["lb"]:
                    box["seed_ok"] = True  # a bounded answer stands; the search raises lb
            cat = CAT()
            for k in range(n):
                if self.root_paths is not None and self.root_paths[k] is not None:
                    paths[k] = self.root_paths[k]
                else:
                    p = self.plan(k, paths, cons[k], 0, cat=cat)
                    if p is None:
                        return Result(None, "infeasible", None, 0, 0, 0, self.generated,
                                      self.ll, reason=f"agent {self.specs[k].id} has no path")
                    paths[k] = p
                cat.add(paths[k])
            if self.opt.w > 1.0 and self.opt.repair and self.root_paths is None:
                self.repair(paths, cons)
            return self._search(paths, cons, cid, box)
        except Timeout:
            if box.get("seed_ok"):
                return Result(self._seed[0], "bounded", self._seed[1], box["lb"], box["root"],
                              box["expanded"], self.generated, self.ll,
                              reason="prioritized seed")
            return Result(None, "timeout", None, box["lb"], box["root"], box["expanded"],
                          self.generated, self.ll)

    def repair(self, paths: list[Path], cons: list[tuple], passes: int = 3) -> None:
        """Focal mode: replan each conflicting root agent against all the others' paths (the
        first pass only saw the agents before it), keeping a path when it has fewer
        conflicts. Every focal path is within w of its own bound, so the root stays a valid
        focal node; far fewer conflicts are left to split on."""
        table = all_conflicts(paths, self.opt.deadline)
        for _ in range(passes):
            involved = sorted({k for pair in table for k in pair})
            better = 0
            for k in involved:
                old = sum(len(table.get((min(k, j), max(k, j)), ())) for j in range(len(paths))
                          if j != k)
                if not old:
                    continue
                p = self.plan(k, paths, cons[k], 0)
                if p is None:
                    continue
                new = 0
                for j, q in enumerate(paths):
                    if j != k:
                        new += len(pair_conflicts(k, j, p, q))
                        if new >= old:
                            break
                if new < old:
                    paths[k] = p
                    conflicts_of(k, paths, table)
                    better += 1
            if not better or not table:
                break

    def distance_bound(self) -> int:
        """Each agent's distance through its targets, summed: the bound before any search."""
        lb0 = 0
        deadline = self.opt.deadline
        for s in self.specs:
            if deadline is not None and time.perf_counter() > deadline:
                raise Timeout
            h = Heuristic(self.world, s)
            d = h(s.start, advance(self.world, s, s.start, 0))
            lb0 += s.start_t + (d if d < INF else 0)
        return lb0

    def seed(self, box: dict) -> tuple[list[Path], int] | None:
        """Focal mode: prioritized paths and their cost. Prioritized planning is fast on warehouse
        maps and its plans are usually well within w of the optimum."""
        pp = prioritized(self.world, self.specs, self.reserved, deadline=self.opt.deadline)
        if pp.paths is None:
            return None
        return pp.paths, sum(p.cost for p in pp.paths)

    def _search(self, paths, cons, cid, box) -> Result:
        """Best-first over nodes by lb + h (w = 1), or focal (w > 1): OPEN by lb + h gives the
        bound, FOCAL = {cost <= w * bound} is expanded fewest-conflicts first. `box` keeps the
        best bound and counts where a Timeout can still read them."""
        root = self.node(paths, cons, cid, all_conflicts(paths, self.opt.deadline), 0)
        root_cost = box["root"] = root.cost
        box["lb"] = max(box["lb"], root.lb)
        opt = self.opt
        w = opt.w
        fr = _Frontier(self, box)
        fr.push(root)
        expanded = 0
        seed = self._seed
        if seed is not None:
            # the root's bound with its WDG, then the seed if it is within w of it
            fr.settle_top()
            fr.raise_lb(fr.open_lb[0][0])
            if seed[1] <= w * box["lb"]:
                return Result(seed[0], "bounded", seed[1], box["lb"], root_cost, 0,
                              self.generated, self.ll, reason="prioritized seed")
        while fr.open_lb:
            if opt.deadline is not None and time.perf_counter() > opt.deadline:
                raise Timeout
            if opt.node_limit is not None and expanded >= opt.node_limit:
                if w > 1.0:
                    fr.settle_top()
                    if fr.open_lb:
                        fr.raise_lb(fr.open_lb[0][0])
                return Result(None, "node-limit", None, box["lb"], root_cost, expanded,
                              self.generated, self.ll)
            if w <= 1.0:
                node = fr.pop_best()
                if node is None:
                    continue
            else:
                node = fr.pop_focal()
                if node is None:
                    break
            fr.closed.add(node.id)
            if node.nconf == 0:
                status = "optimal" if w <= 1.0 else "bounded"
                lb = node.cost if w <= 1.0 else min(box["lb"], node.cost)
                return Result(node.paths, status, node.cost, lb, root_cost, expanded,
                              self.generated, self.ll)
            expanded += 1
            box["expanded"] = expanded
            self._expand(node, fr)
        return Result(None, "infeasible", None, box["lb"], root_cost, expanded, self.generated,
                      self.ll, reason="every branch ran out of paths")

    def _expand(self, node: Node, fr: _Frontier) -> None:
        """Split `node` on its chosen conflict and open its children, or, when a child has
        fewer conflicts at the same cost (within w of the bound in focal mode), bypass: keep
        the parent's constraints (and bound), take the child's better paths."""
        opt, w = self.opt, self.opt.w
        con = self.choose(node)
        kids = []
        for add in self.branches(node, con):
            ch = self.child(node, add)
            if ch is None:
                continue
            if (opt.bypass and ch.nconf < node.nconf
                    and (ch.cost == node.cost if w <= 1.0 else ch.cost <= w * fr.box["lb"])
                    and (opt.bypass_all or con.kind not in ("rect", "corridor", "target"))):
                node.paths = ch.paths
                node.cost = ch.cost
                node.conflicts = ch.conflicts
                node.nconf = ch.nconf
                node.picked = None
                node.h_done = False
                fr.closed.discard(node.id)
                fr.push(node)
                return
            kids.append(ch)
        for ch in kids:
            fr.push(ch)


class _Frontier:
    """The high level's open nodes: OPEN by lb + h (its head gives the bound) and, in focal
    mode, FOCAL (cost <= w * bound, fewest conflicts first) with `pending` the nodes above the
    bound so far; `closed` the nodes expanded. The bound itself is `box["lb"]`."""

    def __init__(self, cbs: CBS, box: dict) -> None:
        self.cbs = cbs
        self.opt = cbs.opt
        self.w = cbs.opt.w
        self.box = box
        self.seq = 0
        self.open_lb: list = []  # (f, nconf, -seq or seq, node)
        self.pending: list = []  # (cost, seq, node), not yet in focal
        self.focal: list = []  # (nconf, -seq or cost, seq, node)
        self.closed: set[int] = set()

    def push(self, nd: Node) -> None:
        opt, w = self.opt, self.w
        self.seq += 1
        seq = self.seq
        heapq.heappush(self.open_lb, (nd.f, nd.nconf, -seq if opt.lifo else seq, nd))
        if w > 1.0:
            if nd.cost <= w * self.box["lb"]:
                heapq.heappush(self.focal, (nd.nconf, -seq if opt.focal_lifo else nd.cost, seq,
                                            nd))
            else:
                heapq.heappush(self.pending, (nd.cost, seq, nd))

    def raise_lb(self, v: int) -> None:
        if v > self.box["lb"]:
            self.box["lb"] = v

    def settle_top(self) -> None:
        """Focal mode: make OPEN's head an expandable node with its WDG computed, so its f
        is the tightest bound known (the bound rises as the search goes)."""
        opt, open_lb = self.opt, self.open_lb
        while open_lb:
            f, _, _, nd = open_lb[0]
            if nd.id in self.closed:
                heapq.heappop(open_lb)
                continue
            if (opt.wdg or opt.cg) and not nd.h_done and nd.conflicts:
                nd.h_done = True
                hv = self.cbs.heuristic(nd)
                if nd.lb + hv > f:
                    nd.h = hv
                    heapq.heapreplace(open_lb, (nd.f, nd.nconf, open_lb[0][2], nd))
                    continue
            break

    def pop_best(self) -> Node | None:
        """Best-first: OPEN's head to expand, its WDG computed first (a node whose bound
        rises goes back, one without a joint solution is closed): None for either."""
        opt = self.opt
        f, _, _, node = heapq.heappop(self.open_lb)
        if node.id in self.closed:
            return None
        if (opt.wdg or opt.cg) and not node.h_done and node.conflicts:
            node.h_done = True
            hv = self.cbs.heuristic(node)
            if hv >= INF:
                self.closed.add(node.id)
                return None  # some pair has no joint solution under these constraints
            if node.lb + hv > f:
                node.h = hv
                self.push(node)
                return None
        self.raise_lb(f)
        return node

    def pop_focal(self) -> Node | None:
        """Focal: raise the bound to OPEN's head, move what is now within w of it to FOCAL,
        and take FOCAL's head (OPEN's if FOCAL is empty); None when nothing is open."""
        opt, focal, pending = self.opt, self.focal, self.pending
        self.settle_top()
        if not self.open_lb:
            return None
        self.raise_lb(self.open_lb[0][0])
        thr = self.w * self.box["lb"]
        while pending and pending[0][0] <= thr:
            e = heapq.heappop(pending)
            if e[-1].id not in self.closed:
                heapq.heappush(focal, (e[-1].nconf, -e[1] if opt.focal_lifo else e[-1].cost,
                                       e[1], e[-1]))
        while focal and focal[0][-1].id in self.closed:
            heapq.heappop(focal)
        return heapq.heappop(focal)[-1] if focal else self.open_lb[0][-1]


def solve(world: World, specs: list[AgentSpec], reserved: Reservations | None = None,
          options: Options = DSFC) -> Result:
    return CBS(world, specs, reserved, options).solve()

