"""Corridor symmetry reasoning for unit agents (Li et al., "Pairwise symmetry reasoning for
multi-agent path finding search", AIJ 2021).

Why: two agents meeting head-on in a corridor (a chain of cells with two free neighbours, like
the 1-wide aisles of warehouse-10-20-10-2-1) make plain CBS branch once per tick of delay:
every constraint lets one of them wait one tick longer, and the conflict reappears. But in any
solution one of them passes the whole corridor first (or goes around it), so one split settles
it: agent 1 may not be at its exit before the other could have come through (T2 + k, k the
corridor length) unless it takes the bypass (T1' - 1); likewise for agent 2. Every solution
satisfies one of the two range constraints, so the split keeps CBS optimal.
"""
from __future__ import annotations

from dataclasses import replace

from .astar import search
from .conflicts import Conflict
from .constraints import Area, ConstraintTable, Edge
from .paths import Path
from .world import INF, AgentSpec, World


def _pos(path: Path, t: int) -> int:
    if t >= path.end:
        return path.final
    return path.states[max(t, path.start_t) - path.start_t][1]


def _entering(world: World, path: Path, other: Path, t: int) -> int:
    deg = world.neighbours(1)
    t = min(t, path.end)
    while t > path.start_t:
        c = _pos(path, t)
        if c == other.final or len(deg[c]) != 2:
            break
        t -= 1
    return t


def _end_behind(world: World, path: Path, start: int) -> tuple[int, int] | None:
    """Walking from `start` away from where the path first moves, the first cell that is not a
    corridor cell (two free neighbours): the corridor's end behind the agent, and its distance."""
    deg = world.neighbours(1)
    ahead = next((a for _, a in path.states if a != start), None)
    if ahead is None:
        return None
    prev, curr = ahead, start
    for steps in range(world.NC):
        nxt = [c for c in deg[curr] if c != prev]
        if len(deg[curr]) != 2 or len(nxt) != 1:
            return curr, steps
        prev, curr = curr, nxt[0]
    return None


def _length(path: Path, t0: int, target: int) -> tuple[int, tuple[int, int] | None]:
    """Corridor length from the agent's entry to `target` along its path, and its first edge."""
    curr, prev = _pos(path, t0), -1
    length, forward, edge, t = 0, True, None, t0
    while curr != target and t < path.end:
        t += 1
        nxt = _pos(path, t)
        if nxt == curr:
            continue
        if nxt == prev:
            forward = not forward
        if forward:
            if edge is None:
                edge = (curr, nxt)
            length += 1
        else:
            length -= 1
        prev, curr = curr, nxt
    return length, edge


def _travel(world: World, spec: AgentSpec, cons: tuple, to: int, block=None,
            limit: int | None = None, deadline: float | None = None) -> int:
    """Earliest tick the agent can be at `to` under its constraints (optionally without the
    corridor edge `block`, in both directions, up to `limit`)."""
    extra = ()
    if block is not None:
        u, v = block
        lim = limit if limit is not None else INF
        extra = tuple(Edge(spec.id, a, b, t) for t in range(spec.start_t, lim + 1)
                      for a, b in ((u, v), (v, u)))
    table = ConstraintTable(world, 1, tuple(cons) + extra)
    p = search(world, replace(spec, goals=(to,)), table, None, hold=False, f_limit=limit,
               node_limit=50_000, deadline=deadline)
    return INF if p is None else p.end


def find_corridor(world: World, con: Conflict, specs: list[AgentSpec], paths: list[Path],
                  cons: list[tuple], deadline: float | None = None,
                  memo: dict | None = None, keys: tuple | None = None,
                  full_length: bool = True) -> Conflict | None:
    """A corridor conflict replacing vertex/edge conflict `con` of two unit agents, or None.
    `memo` keeps travel times by `keys` (what each agent's constraints are known by): the
    same two agents meet in the same corridor in node after node."""
    deg = world.neighbours(1)
    if con.kind == "vertex":
        if len(deg[con.cell]) != 2:
            return None
        ts = con.t
    elif con.kind == "edge":
        u, v = con.e1
        if len(deg[u]) == 2:
            ts = con.t
        elif len(deg[v]) == 2:
            ts = con.t + 1
        else:
            return None
    else:
        return None
    a = [con.a1, con.a2]
    P = [paths[con.a1], paths[con.a2]]
    t = [_entering(world, P[0], P[1], ts), _entering(world, P[1], P[0], ts)]
    if t[0] > t[1]:
        a.reverse()
        P.reverse()
        t.reverse()
    entry = [_pos(P[0], t[0]), _pos(P[1], t[1])]
    behind = [0, 0]
    for i in (0, 1):
        if t[i] == P[i].start_t and len(deg[entry[i]]) == 2:
            # it starts inside the corridor: for the argument it enters at the end behind it
            e = _end_behind(world, P[i], entry[i])
            if e is None:
                return None
            entry[i], behind[i] = e
    if entry[0] == entry[1]:
        return None
    for i in (0, 1):  # each must come through to the other's entry
        if not any(_pos(P[i], tt) == entry[1 - i] for tt in range(t[i], P[i].end + 1)):
            return None
    k, edge = _length(P[0], t[0], entry[1])
    if edge is None or k < 1:
        return None
    if full_length:
        # the split's argument counts the whole corridor between the two ends: an agent that
        # starts inside must retreat out of the end behind it to let the other through
        k += behind[0]
    s0, s1 = specs[a[0]], specs[a[1]]
    if memo is None or keys is None:
        def travel(x, spec, to, block=None, limit=None):
            return _travel(world, spec, cons[x], to, block, limit, deadline)
    else:
        key_of = {con.a1: keys[0], con.a2: keys[1]}

        def travel(x, spec, to, block=None, limit=None):
            key = (key_of[x], to, block, limit)
            v = memo.get(key)
            if v is None:
                if len(memo) > 100_000:
                    memo.clear()
                v = memo[key] = _travel(world, spec, cons[x], to, block, limit, deadline)
            return v
    T0 = travel(a[0], s0, entry[1])
    T1 = travel(a[1], s1, entry[0])
    if T0 >= INF or T1 >= INF or abs(T0 - T1) > k:
        return None
    T0b = travel(a[0], s0, entry[1], edge, T0 + 2 * k + 1)
    T1b = travel(a[1], s1, entry[0], edge, T1 + 2 * k + 1)
    if not (T0b > T0 and T1b > T1):
        return None
    r0 = Area(a[0], (entry[1],), 0, min(T0b - 1, T1 + k))
    r1 = Area(a[1], (entry[0],), 0, min(T1b - 1, T0 + k))
    if not (_visits(P[0], r0) and _visits(P[1], r1)):
        return None
    c1, c2 = ((r0,), (r1,)) if a[0] == con.a1 else ((r1,), (r0,))
    return Conflict(con.a1, con.a2, con.t, "corridor", cell=con.cell, e1=con.e1,
                    priority=con.priority, c1=c1, c2=c2)


def _visits(path: Path, r: Area) -> bool:
    c = r.cells[0]
    return any(_pos(path, tt) == c for tt in range(max(r.t0, path.start_t), r.t1 + 1))
