"""Conflicts between two heterogeneous paths, and their classification.

Two agents conflict at tick t when their occupied cells overlap (a footprint at rest, or both
footprints of a move in progress, or the end footprint of an agent that has stopped), or when two
unit agents swap cells between t and t+1. Swaps need no other case: two squares that pass each
other in one tick overlap at t or t+1 unless both are 1×1, and a slow agent mid-move still covers
the cell it left, so any crossing with it is an overlap at a tick.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .paths import Path

CARDINAL, SEMI, NON = 2, 1, 0


@dataclass
class Conflict:
    a1: int  # agent indices
    a2: int
    t: int
    kind: str  # "vertex" | "edge" | "rect"
    cell: int = -1  # vertex: one cell both occupy at t
    e1: tuple[int, int] = (-1, -1)  # edge: a1 moves e1[0] -> e1[1] during [t, t+1]
    priority: int = -1
    c1: tuple = field(default=(), repr=False)  # rectangle: barrier constraints of each branch
    c2: tuple = field(default=(), repr=False)


def pair_conflicts(i: int, j: int, P: Path, Q: Path) -> list[Conflict]:
    """Every conflicting tick of paths P (agent i) and Q (agent j), earliest first."""
    NC = P.NC
    at: dict[int, int] = {}
    for k in P.keys & Q.keys:
        t, c = divmod(k, NC)
        if c < at.get(t, NC):
            at[t] = c
    for A, B in ((P, Q), (Q, P)):
        if B.end > A.end:
            fin = A.final_cells
            lastb = B.last_at
            aend = A.end
            for c in fin:
                if lastb.get(c, -1) > aend:
                    break
            else:
                continue  # B never comes onto A's final cells after A stopped
            for t in range(max(A.end + 1, B.start_t), B.end + 1):
                if t in at:
                    continue
                hit = fin.intersection(B.occ[t - B.start_t])
                if hit:
                    at[t] = min(hit)
    out = [Conflict(i, j, t, "vertex", cell=c) for t, c in at.items()]
    if P.edges and Q.edges:
        for t, u, v in P.edges & Q.redges:
            if t not in at and t + 1 not in at:
                out.append(Conflict(i, j, t, "edge", e1=(u, v)))
    out.sort(key=lambda c: c.t)
    return out


def first_conflict(paths: list[Path]) -> Conflict | None:
    """The earliest conflict among all paths (used by checks and plain solvers)."""
    best = None
    n = len(paths)
    for i in range(n):
        for j in range(i + 1, n):
            cs = pair_conflicts(i, j, paths[i], paths[j])
            if cs and (best is None or cs[0].t < best.t):
                best = cs[0]
    return best


def all_conflicts(paths: list[Path]) -> dict[tuple[int, int], list[Conflict]]:
    """Conflicts per pair of agents (pairs without any are left out)."""
    out: dict[tuple[int, int], list[Conflict]] = {}
    n = len(paths)
    for i in range(n):
        for j in range(i + 1, n):
            cs = pair_conflicts(i, j, paths[i], paths[j])
            if cs:
                out[(i, j)] = cs
    return out


def conflicts_of(k: int, paths: list[Path], table: dict[tuple[int, int], list[Conflict]]) -> None:
    """Recompute, in place, every pair entry of `table` involving agent k."""
    P = paths[k]
    for j, Q in enumerate(paths):
        if j == k:
            continue
        key = (k, j) if k < j else (j, k)
        cs = pair_conflicts(key[0], key[1], paths[key[0]], paths[key[1]]) if P is not None else []
        if cs:
            table[key] = cs
        else:
            table.pop(key, None)
